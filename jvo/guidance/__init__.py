"""A global guide over the inflated obstacles: a visibility roadmap and look-ahead references.

Local planners (velocity obstacles, MPC towards the goal) stall against a wall between an agent
and its goal. A `Roadmap` gives each agent an intermediate reference, ``lookahead`` metres ahead
along its shortest obstacle-free path, so that it heads for the gaps between obstacles.

Roadmap, per distinct agent radius ``r`` (clearance ``c = r + margin``):

- *Nodes*: the corners of every polygon grown by ``c``. The exterior angle ``θ`` of a vertex
  ``v`` (between the outward normals of its two edges) is split into ``k = ceil(θ / max_arc)``
  equal parts; the nodes are the ``k`` vertices of the polygon that circumscribes the rounded
  corner (the arc of radius ``c`` about ``v``): ``v + c / cos(θ / 2k) · u_q`` with ``u_q`` the unit
  directions at the middle of each part. They lie in the normal cone of ``v``, so their distance
  to the polygon is ``c / cos(θ / 2k) ≥ c``; at the default ``max_arc = π/6`` a square corner gets
  3 nodes and a path around it is at most 2.4 % longer than the arc (0.037·c per right angle).
  Nodes closer than ``r + margin/2`` to another polygon (obstacles that touch or nearly touch)
  are dropped.
- *Edges*: node pairs whose segment keeps a distance ``≥ r + 1e-6`` m from every polygon
  (exact: the kernel of `segment_distance` behind cheap exact filters), weighted by length.
- *Goals*: each distinct (radius, goal) is joined to the nodes it sees (distance ``≥ r``) by
  directed goal → node edges; one `scipy.sparse.csgraph.dijkstra` call from all goals gives every
  node's distance to every goal and its next hop (no path passes through another goal).

Query from a position ``p`` (`Roadmap.plan`, `Roadmap.references`): the goal itself when the
segment ``p → goal`` keeps distance ``≥ r``; else the node ``k`` minimising
``‖p − x_k‖ + D_goal(k)`` among the nodes ``p`` sees at distance ``≥ r`` (the agent's own radius,
not the margin: a position inside the ``c`` band still sees its way out), then the roadmap's
shortest path. Fallbacks, which never raise nor give NaN: a position that sees no node (it is
closer than ``r`` to an obstacle, or walled in) goes to the nearest node that has a path; when
no node has one (the goal is walled off or inside an obstacle) the route is the straight line to
the goal. `Route.status` says which case applied. `Roadmap.references` walks each route
``lookahead`` metres, and returns the goal itself when it is in sight or the route is shorter.
"""

from ._roadmap import EDGE_TOL as EDGE_TOL
from ._roadmap import Roadmap as Roadmap
from ._roadmap import Route as Route
from ._roadmap import RouteStatus as RouteStatus
from ._segments import segment_distance as segment_distance

__all__ = ["Roadmap", "Route", "RouteStatus", "segment_distance"]
