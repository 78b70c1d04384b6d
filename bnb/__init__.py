"""bnb: a small branch-and-bound for disjunctive QPs over warm-started ProxQP relaxations."""
