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

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ._errors import ScenarioError, StateError
from .obstacles import check_polygon, signed_distance

__all__ = ["Roadmap", "Route", "RouteStatus", "segment_distance"]

EDGE_TOL = 1e-6  # [m] node-to-node segments keep at least r + EDGE_TOL from every polygon
_CANDIDATES = 16  # nodes tested for visibility per agent and round, in order of path length
_CHUNK = 2**18  # (segment, polygon) pairs per block of the exact distance kernel


class RouteStatus(enum.Enum):
    """How a route was found."""

    GOAL_VISIBLE = "The straight segment to the goal is clear: the route is that segment."
    ROADMAP = "The shortest path through the roadmap from a node the position sees."
    NEAREST_NODE = (
        "The position sees no roadmap node (it overlaps or nearly overlaps an obstacle, or is "
        "walled in): the route starts at the nearest node that has a path to the goal; its first "
        "segment is not checked."
    )
    NO_PATH = (
        "No roadmap node has a path to the goal (goal inside or walled off by obstacles): the "
        "route is the straight segment to the goal, not checked."
    )


_STATUSES = tuple(RouteStatus)  # the int codes of `Roadmap._first_hops`


@dataclasses.dataclass(frozen=True)
class Route:
    """One agent's route to its goal.

    Attributes:
        points: (m, 2) float64 [m] polyline from the position to the goal (m >= 2).
        length: its length [m].
        status: a `RouteStatus`.
    """

    points: np.ndarray
    length: float
    status: RouteStatus


@dataclasses.dataclass(frozen=True)
class _Packed:
    """Convex polygons padded to E edges, by components (the padding repeats the closing edge).

    ``sx, sy`` (O, E) edge starts [m]; ``dx, dy`` (O, E) edge vectors [m]; ``inv`` (O, E)
    ``1 / ‖d‖²`` [1/m²]; ``nx, ny`` (O, E) unit outward normals; ``c`` (O, E) offsets [m];
    ``centre`` (O, 2), ``reach`` (O,) bounding circles [m].
    """

    sx: np.ndarray
    sy: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    inv: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    c: np.ndarray
    centre: np.ndarray
    reach: np.ndarray


def _pack(polygons) -> _Packed:
    O = len(polygons)
    E = max((len(p) for p in polygons), default=3)
    s = np.zeros((O, E, 2))
    d = np.zeros((O, E, 2))
    for o, v in enumerate(polygons):
        m = len(v)
        e = np.roll(v, -1, axis=0) - v
        s[o, :m], s[o, m:] = v, v[-1]
        d[o, :m], d[o, m:] = e, e[-1]
    ee = np.sum(d * d, axis=-1)
    inv = np.divide(1.0, ee, out=np.zeros_like(ee), where=ee > 0.0)
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1) * np.sqrt(inv)[..., None]
    centre = 0.5 * (s.min(axis=1) + s.max(axis=1)) if O else np.zeros((0, 2))
    reach = np.linalg.norm(s - centre[:, None], axis=-1).max(axis=1) if O else np.zeros(0)
    return _Packed(
        s[..., 0],
        s[..., 1],
        d[..., 0],
        d[..., 1],
        inv,
        n[..., 0],
        n[..., 1],
        np.sum(n * s, axis=-1),
        centre,
        reach,
    )


def _sq_point_segment(px, py, ax, ay, dx, dy, inv):
    """Squared distance from points ``p`` to segments ``a + t d``, t in [0, 1]; broadcast."""
    ux, uy = px - ax, py - ay
    t = np.clip((ux * dx + uy * dy) * inv, 0.0, 1.0)
    ux -= t * dx
    uy -= t * dy
    return ux * ux + uy * uy


def _pair_sq_distance(a, b, P: _Packed, o) -> np.ndarray:
    """Exact squared distance between segments and convex polygons, pair by pair; 0 when they meet.

    Disjoint: the minimum of the endpoint-to-edge and vertex-to-segment distances. Meeting: no
    separating axis among the polygon's edge normals and the segment's normal.

    Args:
        a, b: (K, 2) [m] segment ends; P: packed polygons; o: (K,) polygon of each pair.

    Returns:
        (K,) [m²].
    """
    sx, sy, dx, dy, inv = (np.take(x, o, axis=0) for x in (P.sx, P.sy, P.dx, P.dy, P.inv))
    ax, ay, bx, by = a[:, :1], a[:, 1:], b[:, :1], b[:, 1:]  # shape: (K, 1)
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    einv = np.divide(1.0, ee, out=np.zeros_like(ee), where=ee > np.finfo(float).tiny)  # else a point
    d2 = np.minimum(
        np.minimum(
            _sq_point_segment(ax, ay, sx, sy, dx, dy, inv), _sq_point_segment(bx, by, sx, sy, dx, dy, inv)
        ),
        _sq_point_segment(sx, sy, ax, ay, ex, ey, einv),
    ).min(axis=1)
    nx, ny, c = (np.take(x, o, axis=0) for x in (P.nx, P.ny, P.c))  # shape: (K, E)
    by_edge = np.any(np.minimum(nx * ax + ny * ay, nx * bx + ny * by) > c, axis=1)
    pv = ex * sy - ey * sx  # shape: (K, E), vertices on the segment's normal (-e_y, e_x)
    pm = (ex * ay - ey * ax)[:, 0]
    by_segment = (pm > pv.max(axis=1)) | (pm < pv.min(axis=1))
    return np.where(by_edge | by_segment, d2, 0.0)


def segment_distance(a, b, obstacles) -> np.ndarray:
    """Exact Euclidean distance from segments to convex polygons (0 when they touch or cross).

    Args:
        a: (S, 2) float64 [m] segment starts.
        b: (S, 2) float64 [m] segment ends (a point when ``a == b``).
        obstacles: sequence of O (m_o, 2) CCW convex polygons [m].

    Returns:
        (S, O) float64 [m], ``min_{s in [0,1]} dist(a + s (b − a), polygon)``.
    """
    a = np.atleast_2d(np.asarray(a, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b, dtype=np.float64))
    P = _pack([np.asarray(p, dtype=np.float64) for p in obstacles])
    S, O = a.shape[0], P.reach.shape[0]
    ss, oo = (x.ravel() for x in np.meshgrid(np.arange(S), np.arange(O), indexing="ij"))
    return np.sqrt(_pair_sq_distance(a[ss], b[ss], P, oo)).reshape(S, O)


def _meets(num, den) -> np.ndarray:
    """Cyrus–Beck: does ``a + t e``, t in [0, 1], meet ``{p : n_k · p <= c_k for all k}``?

    Args:
        num: (K, E) ``c_k − n_k · a``; den: (K, E) ``n_k · e``.

    Returns:
        (K,) bool (touching counts).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den  # ±inf or NaN where den == 0: masked out below
    enter = np.maximum(np.where(den < 0.0, t, -np.inf).max(axis=1), 0.0)
    leave = np.minimum(np.where(den > 0.0, t, np.inf).min(axis=1), 1.0)
    return (enter <= leave) & ~np.any((den == 0.0) & (num < 0.0), axis=1)


def _near(a, b, need, P: _Packed) -> np.ndarray:
    """(S, O) bool: the segment comes within ``need`` of the polygon's bounding circle."""
    ex, ey = b[:, :1] - a[:, :1], b[:, 1:] - a[:, 1:]  # shape: (S, 1)
    ee = ex * ex + ey * ey
    d2 = _sq_point_segment(
        P.centre[None, :, 0],
        P.centre[None, :, 1],
        a[:, :1],
        a[:, 1:],
        ex,
        ey,
        np.divide(1.0, ee, out=np.zeros_like(ee), where=ee > 0.0),
    )
    return d2 < (P.reach[None] + need[:, None]) ** 2


def _clear(a, b, need, P: _Packed) -> np.ndarray:
    """Whether each segment keeps a distance ``>= need`` from every polygon.

    Filters, each exact for what it decides: the segment clears the polygon's bounding circle
    by ``need`` (clear); every vertex is farther than ``need`` on one side of the segment's line
    (clear); the segment meets the polygon (Cyrus–Beck clipping: blocked); the remaining pairs
    go through `_pair_sq_distance`.

    Args:
        a, b: (S, 2) [m]; need: (S,) [m] (at least 1e-9: a segment that touches a polygon is
            never clear); P: the packed polygons.

    Returns:
        (S,) bool.
    """
    S = a.shape[0]
    ok = np.ones(S, dtype=bool)
    if S == 0 or P.reach.shape[0] == 0:
        return ok
    need = np.maximum(need, 1e-9)
    ex, ey = b[:, :1] - a[:, :1], b[:, 1:] - a[:, 1:]  # shape: (S, 1)
    ee = ex * ex + ey * ey
    ss, oo = np.nonzero(_near(a, b, need, P))  # shape: (K,) each
    for k in range(0, ss.size, _CHUNK):
        s, o = ss[k : k + _CHUNK], oo[k : k + _CHUNK]
        ax, ay, sx, sy = a[s, :1], a[s, 1:], ex[s], ey[s]  # shape: (k, 1)
        # the segment's line: every vertex farther than need on one side -> clear
        side = sx * (np.take(P.sy, o, axis=0) - ay) - sy * (np.take(P.sx, o, axis=0) - ax)
        reach = need[s, None] * np.sqrt(ee[s])  # shape: (k, 1)
        keep = np.flatnonzero(~(np.all(side > reach, axis=1) | np.all(side < -reach, axis=1)))
        s, o, ax, ay, sx, sy = s[keep], o[keep], ax[keep], ay[keep], sx[keep], sy[keep]
        nx, ny = np.take(P.nx, o, axis=0), np.take(P.ny, o, axis=0)  # shape: (k', E)
        inside = _meets(np.take(P.c, o, axis=0) - nx * ax - ny * ay, nx * sx + ny * sy)
        ok[s[inside]] = False
        s, o = s[~inside], o[~inside]
        d2 = _pair_sq_distance(a[s], b[s], P, o)
        ok[s[d2 < need[s] ** 2]] = False
    return ok


def _corner_nodes(v: np.ndarray, c: float, max_arc: float) -> np.ndarray:
    """Vertices of the polygon grown by ``c``, its rounded corners circumscribed: (q, 2) [m]."""
    e = np.roll(v, -1, axis=0) - v
    n_next = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)
    n_prev = np.roll(n_next, 1, axis=0)  # normal of the edge ending at each vertex
    phi0 = np.arctan2(n_prev[:, 1], n_prev[:, 0])
    theta = np.arctan2(
        n_prev[:, 0] * n_next[:, 1] - n_prev[:, 1] * n_next[:, 0], np.sum(n_prev * n_next, axis=1)
    )  # exterior angle, (0, π)
    k = np.maximum(1, np.ceil(theta / max_arc - 1e-9)).astype(int)
    j = np.repeat(np.arange(len(v)), k)
    q = np.arange(j.size) - np.repeat(np.cumsum(k) - k, k)  # 0..k_j-1 within each vertex
    step = theta[j] / k[j]
    ang = phi0[j] + (q + 0.5) * step
    return v[j] + (c / np.cos(0.5 * step))[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)


class Roadmap:
    """Visibility roadmap of the inflated obstacles, per agent radius, with goal distances.

    See the module docstring for the construction and the query rules.

    Args:
        obstacles: sequence of (m_o, 2) CCW convex polygons [m].
        radii: (n,) agent radii [m].
        goals: (n, 2) agent goals [m].
        margin: extra clearance of the roadmap nodes beyond each radius [m].
        max_arc: largest angle of a rounded corner covered by one node [rad].

    Raises:
        ScenarioError: an invalid polygon, radii or goals of the wrong shape, or a negative
            radius or margin.
    """

    def __init__(self, obstacles, radii, goals, margin: float = 0.15, *, max_arc: float = math.pi / 6):
        self.obstacles = tuple(check_polygon(p, f"obstacles[{o}]") for o, p in enumerate(obstacles))
        radii = np.asarray(radii, dtype=np.float64)
        goals = np.asarray(goals, dtype=np.float64)
        n = radii.shape[0] if radii.ndim == 1 else -1
        if radii.ndim != 1 or goals.shape != (n, 2):
            raise ScenarioError(f"radii must be (n,) and goals (n, 2), got {radii.shape} and {goals.shape}.")
        if not (np.all(np.isfinite(radii)) and np.all(radii >= 0) and np.all(np.isfinite(goals))):
            raise ScenarioError(f"radii must be finite and >= 0 and goals finite, got {radii}, {goals}.")
        if not (math.isfinite(margin) and margin >= 0):
            raise ScenarioError(f"margin must be a finite number of metres >= 0, got {margin}.")
        if not (0 < max_arc < math.pi):
            raise ScenarioError(f"max_arc must be in (0, π) rad, got {max_arc}.")
        self.radii, self.goals, self.margin = radii, goals, float(margin)
        self._packed = _pack(self.obstacles)
        classes, agent_class = np.unique(radii, return_inverse=True)

        # nodes of every radius class, concatenated; edges inside each class only
        nodes, node_class, rows, cols = [], [], [], []
        count = 0
        for ci, r in enumerate(classes):
            pts = [_corner_nodes(v, r + margin, max_arc) for v in self.obstacles]
            x = np.concatenate(pts) if pts else np.zeros((0, 2))
            for v in self.obstacles:
                x = x[signed_distance(x, v) >= r + 0.5 * margin]
            i, j = np.triu_indices(x.shape[0], 1)
            vis = _clear(x[i], x[j], np.full(i.size, r + EDGE_TOL), self._packed)
            rows += [count + i[vis], count + j[vis]]
            cols += [count + j[vis], count + i[vis]]
            nodes.append(x)
            node_class.append(np.full(x.shape[0], ci))
            count += x.shape[0]
        M = count
        self._nodes = np.concatenate(nodes) if nodes else np.zeros((0, 2))
        self._node_class = np.concatenate(node_class) if node_class else np.zeros(0, int)

        # one graph vertex per distinct (radius class, goal): directed goal -> visible node edges
        keys, agent_goal = np.unique(np.column_stack([agent_class, goals]), axis=0, return_inverse=True)
        agent_goal = agent_goal.reshape(-1)
        G = keys.shape[0]
        gk, kk = np.nonzero(keys[:, 0][:, None] == self._node_class[None, :])  # same class pairs
        ga = keys[gk, 1:]
        vis = _clear(ga, self._nodes[kk], classes[keys[gk, 0].astype(int)], self._packed)
        rows.append(M + gk[vis])
        cols.append(kk[vis])
        self._points = np.concatenate([self._nodes, keys[:, 1:]])  # shape: (M + G, 2)
        rows, cols = np.concatenate(rows).astype(int), np.concatenate(cols).astype(int)
        w = np.maximum(np.linalg.norm(self._points[rows] - self._points[cols], axis=1), 1e-12)
        graph = csr_matrix((w, (rows, cols)), shape=(M + G, M + G))
        if G:
            dist, pred = dijkstra(graph, directed=True, indices=M + np.arange(G), return_predecessors=True)
        else:
            dist, pred = np.zeros((0, M)), np.zeros((0, M), int)
        self._goal_vertex = M + agent_goal  # shape: (n,), index into _points
        self._to_goal = dist[agent_goal, :M]  # shape: (n, M) [m], inf: no path / other class
        self._next = pred[agent_goal, :M]  # shape: (n, M) next vertex towards the goal, < 0: none

    @property
    def nodes(self) -> np.ndarray:
        """(M, 2) [m] roadmap nodes of all radius classes."""
        return self._nodes

    def _check_positions(self, positions, agents) -> np.ndarray:
        p = np.asarray(positions, dtype=np.float64)
        if p.shape != (agents.size, 2) or not np.all(np.isfinite(p)):
            raise StateError(
                f"positions must be a finite ({agents.size}, 2) array [m], got shape {p.shape}"
                + ("" if p.shape != (agents.size, 2) else " with NaN or inf")
                + "."
            )
        return p

    def _first_hops(self, p: np.ndarray, agents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First vertex of each route and its status.

        Nodes are tested for visibility in order of the route length through them,
        ``‖p − x_k‖ + D_goal(k)``, ``_CANDIDATES`` per agent and round (the first round also tests
        the goals, and the positions themselves: one closer than its radius to an obstacle sees
        nothing and skips the other rounds). The first visible node is the optimum over the
        visible ones.

        Args:
            p: (a, 2) [m] positions of ``agents`` (a,).

        Returns:
            hop: (a,) index into ``_points`` (the goal vertex for GOAL_VISIBLE / NO_PATH);
            status: (a,) int, the position of the `RouteStatus` member in the enum.
        """
        a = agents.size
        need = self.radii[agents]
        goal = self._goal_vertex[agents]
        hop = goal.copy()
        status = np.zeros(a, dtype=int)  # GOAL_VISIBLE
        M = self._nodes.shape[0]
        gx = p[:, :1] - self._nodes[None, :, 0]
        gy = p[:, 1:] - self._nodes[None, :, 1]
        gap = np.sqrt(gx * gx + gy * gy)  # shape: (a, M) [m]
        cost = gap + self._to_goal[agents]
        order = np.argsort(cost, axis=1)
        n_finite = np.sum(np.isfinite(cost), axis=1)
        found = ~_near(p, self._points[goal], need, self._packed).any(axis=1)  # goal in sight
        ask = np.flatnonzero(~found)  # goals tested in the first round
        stuck = np.zeros(a, dtype=bool)  # closer than its radius to an obstacle
        for start in range(0, max(M, 1), _CANDIDATES):
            live = np.flatnonzero(~found & ~stuck & (n_finite > start))
            cand = order[live, start : start + _CANDIDATES]  # shape: (l, c)
            rr, cc = np.nonzero(np.arange(start, start + cand.shape[1])[None] < n_finite[live, None])
            seg_a, seg_b, seg_need = p[live[rr]], self._nodes[cand[rr, cc]], need[live[rr]]
            if start == 0:  # also the goals, and the positions themselves
                seg_a = np.concatenate([p[ask], p[ask], seg_a])
                seg_b = np.concatenate([self._points[goal[ask]], p[ask], seg_b])
                seg_need = np.concatenate([need[ask], need[ask], seg_need])
            ok_all = _clear(seg_a, seg_b, seg_need, self._packed)
            if start == 0:
                found[ask[ok_all[: ask.size]]] = True  # the goal itself: keep it
                stuck[ask[~ok_all[ask.size : 2 * ask.size]]] = True  # sees nothing: no more rounds
                ok_all = ok_all[2 * ask.size :]
            if cand.size:
                ok = np.zeros(cand.shape, dtype=bool)
                ok[rr, cc] = ok_all
                hit = ok.any(axis=1) & ~found[live]
                first = cand[np.arange(live.size), np.argmax(ok, axis=1)]
                hop[live[hit]] = first[hit]
                status[live[hit]] = 1  # ROADMAP
                found[live[hit]] = True
            if not np.any(~found & ~stuck & (n_finite > start + _CANDIDATES)):
                break
        rest = np.flatnonzero(~found)
        has_path = n_finite[rest] > 0
        if M and rest.size:
            near = np.where(np.isfinite(cost[rest]), gap[rest], np.inf).argmin(axis=1)
            hop[rest[has_path]] = near[has_path]
        status[rest[has_path]] = 2  # NEAREST_NODE
        status[rest[~has_path]] = 3  # NO_PATH
        return hop, status

    def plan(self, agent: int, position) -> Route:
        """The route of ``agent`` from ``position`` (2,) [m] to its goal (see the module rules).

        Raises:
            ScenarioError: no such agent. StateError: a position that is not a finite (2,) array.
        """
        n = self.radii.shape[0]
        if not 0 <= int(agent) < n:
            raise ScenarioError(f"agent must be in [0, {n}), got {agent}.")
        agent = int(agent)
        position = np.asarray(position, dtype=np.float64)
        if position.shape != (2,):
            raise StateError(f"position must be a (2,) array [m], got shape {position.shape}.")
        p = self._check_positions(position[None], np.array([agent]))
        hop, status = self._first_hops(p, np.array([agent]))
        pts = [p[0]]
        v, goal = int(hop[0]), int(self._goal_vertex[agent])
        while v != goal:
            pts.append(self._points[v])
            v = int(self._next[agent, v])
        pts.append(self._points[goal])
        pts = np.array(pts)
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        return Route(pts, length, _STATUSES[int(status[0])])

    def path(self, agent: int, position) -> np.ndarray:
        """(m, 2) [m] polyline from ``position`` to the goal of ``agent`` (`plan`'s points)."""
        return self.plan(agent, position).points

    def references(self, positions, lookahead) -> np.ndarray:
        """Look-ahead points on every agent's route.

        Args:
            positions: (n, 2) float64 [m] current positions of all agents.
            lookahead: float or (n,) [m] >= 0, distance along the route.

        Returns:
            (n, 2) float64 [m]: the point ``lookahead`` along each route, or the goal when the
            goal is in sight or the route is shorter.

        Raises:
            StateError: positions of the wrong shape or not finite.
            ScenarioError: a negative or non-finite look-ahead.
        """
        n = self.radii.shape[0]
        agents = np.arange(n)
        p = self._check_positions(positions, agents)
        left = np.broadcast_to(np.asarray(lookahead, dtype=np.float64), (n,)).copy()
        if not (np.all(np.isfinite(left)) and np.all(left >= 0)):
            raise ScenarioError(f"lookahead must be finite and >= 0 [m], got {lookahead}.")
        out = self.goals.copy()
        if not self.obstacles:
            return out
        hop, _ = self._first_hops(p, agents)
        goal = self._goal_vertex
        walk = np.flatnonzero(hop != goal)  # routes through the roadmap: walk them
        cur = p[walk]
        nxt = hop[walk]
        while walk.size:
            seg = self._points[nxt] - cur
            length = np.linalg.norm(seg, axis=1)
            inside = left[walk] <= length
            frac = left[walk] / np.where(length > 0.0, length, 1.0)
            out[walk[inside]] = cur[inside] + frac[inside, None] * seg[inside]
            step = ~inside & (nxt != goal[walk])  # past this vertex, not yet at the goal
            left[walk[step]] -= length[step]
            cur = self._points[nxt[step]]
            nxt = self._next[walk[step], nxt[step]]
            walk = walk[step]
        return out
