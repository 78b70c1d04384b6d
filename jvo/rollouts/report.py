"""The empirical risk of a team's plans (`empirical_risk`, `RiskReport`) with Wilson intervals."""

from __future__ import annotations

import dataclasses
import statistics

import jax
import numpy as np

from .rows import team_rows
from .sampling import violation_counts

__all__ = ["RiskReport", "empirical_risk", "wilson_interval"]


def wilson_interval(k, n, confidence: float = 0.95):
    """Wilson score interval of a binomial proportion ``k / n``.

    ``(p̂ + z²/2n ± z sqrt(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n)`` with ``z = Φ⁻¹(1 − (1 − c)/2)``.

    Args:
        k: (...) int successes (array-like).
        n: (...) int trials (> 0; broadcast against `k`).
        confidence: two-sided level in (0, 1).

    Returns:
        (low, high) float64 arrays in [0, 1] (NaN where n = 0).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}.")
    z = statistics.NormalDist().inv_cdf(1.0 - (1.0 - confidence) / 2.0)
    k, n = np.asarray(k, dtype=np.float64), np.asarray(n, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        denom = 1.0 + z * z / n
        centre = (p + z * z / (2 * n)) / denom
        half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    low = np.where(k == 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    high = np.where(k == n, 1.0, np.clip(centre + half, 0.0, 1.0))
    return np.minimum(low, p), np.maximum(high, p)


@dataclasses.dataclass(frozen=True, eq=False)
class RiskReport:
    """Empirical risk of every agent's plan at one control step.

    Attributes:
        rows: dict of (R,) arrays, one entry per existing row:

            - ``agent``: int, the ego agent i;
            - ``kind``: str, ``"vo"`` or ``"obstacle"``;
            - ``other``: int, neighbour j or polygon o;
            - ``step``: int, k (0-based: x_{k+1});
            - ``side``: int, side m or edge e;
            - ``active``: bool, the plan's chosen side;
            - ``soft``: bool, the agent's plan was soft (no promise);
            - ``allocated``: float64 δ_row, the allocated risk;
            - ``violations``: int64 samples violating the row;
            - ``frequency``: float64 ``violations / S``;
            - ``low``, ``high``: float64 the Wilson interval of the frequency.
        groups: the same keys per disjunction (no ``side``/``active``), the event "every side
            violated" (inside the velocity obstacle / the polygon).
        joint: dict of (n, N, kinds) float64 arrays: ``frequency``, ``low``, ``high`` of "some
            active row of the kind violated at step k", ``inside`` the frequency of "inside some
            forbidden set", and ``budget`` (δ_i / ε_i); ``kinds`` names the last axis and
            ``soft`` (n,) bool marks the soft plans.
        horizon: dict: ``frequency`` (n, kinds) float64 of "some active row violated at some
            step" (not bounded by δ_i: the chance constraints are per step, SPEC §4), and
            ``kinds``.
        n_samples: S, the samples drawn per agent.
        confidence: the intervals' level.
    """

    rows: dict
    groups: dict
    joint: dict
    horizon: dict
    n_samples: int
    confidence: float

    def violations(self) -> dict:
        """Active rows of hard plans whose interval lies above the allocated risk (none expected).

        Returns:
            The `rows` dict restricted to those rows.
        """
        r = self.rows
        bad = r["active"] & ~r["soft"] & (r["low"] > r["allocated"])
        return {k: v[bad] for k, v in r.items()}

    @property
    def within_bounds(self) -> bool:
        """Every active row of a hard plan, and every hard agent's per-step joint risk, is
        consistent with its bound (the Wilson interval reaches down to it)."""
        j = self.joint
        soft = self.joint["soft"]
        joint_ok = np.all((j["low"] <= j["budget"]) | soft[:, None, None])
        return bool(self.violations()["agent"].size == 0 and joint_ok)

    def to_markdown(self, top: int = 10) -> str:
        """The ``top`` active rows with the largest frequency / allocation ratio, as a table."""
        r = self.rows
        idx = np.flatnonzero(r["active"])
        order = idx[np.argsort(-(r["frequency"][idx] / r["allocated"][idx]))][:top]
        lines = [
            "| agent | kind | other | step | side | allocated | empirical | Wilson interval | soft |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for t in order:
            lines.append(
                f"| {r['agent'][t]} | {r['kind'][t]} | {r['other'][t]} | {r['step'][t] + 1} | "
                f"{r['side'][t]} | {r['allocated'][t]:.2e} | {r['frequency'][t]:.2e} | "
                f"[{r['low'][t]:.2e}, {r['high'][t]:.2e}] | {'yes' if r['soft'][t] else ''} |"
            )
        return "\n".join(lines)


def empirical_risk(
    planner,
    states,
    plans=None,
    team=None,
    *,
    n_samples: int = 100_000,
    seed: int = 0,
    confidence: float = 0.95,
    chunk: int | None = None,
) -> RiskReport:
    """Empirical risk of every agent's plan at one control step, against its allocation.

    Args:
        planner: a `jvo.Planner` (its params, risk bounds and group layout).
        states: (n, nx) float64 observed team states x̂_0 [m, m, m/s, m/s].
        plans: the plans made from ``states``; None plans them now (``planner.plan_team``, which
            advances the planner's warm-start state).
        team: the numpy team arrays of ``states`` (default: ``planner.team(states)``).
        n_samples: Monte-Carlo samples per agent.
        seed: the samples' key (``jax.random.key(seed)``).
        confidence: level of the Wilson intervals.
        chunk: samples per chunk inside the jitted call (memory / speed trade-off).

    Returns:
        A `RiskReport`.
    """
    states = np.asarray(states, dtype=np.float64)
    if states.dtype != np.float64 or not jax.config.jax_enable_x64:
        raise TypeError("rollouts need float64: call jax.config.update('jax_enable_x64', True) first.")
    if team is None:
        team = planner.team(states)
    if plans is None:
        plans = planner.plan_team(team, states)
    us = np.stack([np.asarray(p.u, dtype=np.float64) for p in plans])
    soft = np.array([bool(p.stats.soft) for p in plans])
    key = jax.random.key(int(seed))
    rows, groups, kinds = {}, {}, []
    joint = {k: [] for k in ("count", "inside", "budget")}
    horizon = []
    S = None
    for block in team_rows(planner, team, states, plans):
        c = violation_counts(block, states, us, planner.params, key, n_samples, chunk)
        S = c["n_samples"]
        kinds.append(block.kind)
        n, G, M = block.bounds.shape
        sel = np.nonzero(block.valid)
        agent = sel[0]
        _append(
            rows,
            agent=agent,
            kind=np.full(agent.size, block.kind),
            other=block.others[sel[:2]],
            step=block.steps[sel[:2]],
            side=block.sides[sel],
            active=block.active[sel],
            soft=soft[agent],
            allocated=block.risk[sel],
            violations=c["rows"][sel],
        )
        gsel = np.nonzero(block.valid.any(axis=-1))
        _append(
            groups,
            agent=gsel[0],
            kind=np.full(gsel[0].size, block.kind),
            other=block.others[gsel],
            step=block.steps[gsel],
            soft=soft[gsel[0]],
            allocated=np.where(block.active, block.risk, 0.0).sum(-1)[gsel],
            violations=c["groups"][gsel],
        )
        joint["count"].append(c["joint"])
        joint["inside"].append(c["joint_groups"])
        joint["budget"].append(np.broadcast_to(block.budget[:, None], c["joint"].shape))
        horizon.append(c["horizon"])
    for table in (rows, groups):
        table["frequency"] = table["violations"] / S
        table["low"], table["high"] = wilson_interval(table["violations"], S, confidence)
    count = np.stack(joint["count"], axis=-1)
    low, high = wilson_interval(count, S, confidence)
    return RiskReport(
        rows=rows,
        groups=groups,
        joint={
            "frequency": count / S,
            "low": low,
            "high": high,
            "inside": np.stack(joint["inside"], axis=-1) / S,
            "budget": np.stack(joint["budget"], axis=-1),
            "kinds": tuple(kinds),
            "soft": soft,
        },
        horizon={"frequency": np.stack(horizon, axis=-1) / S, "kinds": tuple(kinds)},
        n_samples=int(S),
        confidence=float(confidence),
    )


def _append(table: dict, **columns) -> None:
    for k, v in columns.items():
        v = np.asarray(v)
        table[k] = np.concatenate([table[k], v]) if k in table else v
