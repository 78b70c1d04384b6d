"""The visibility roadmap of `jvo.guidance`: its construction, routes and look-ahead references."""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .._errors import ScenarioError, StateError
from ..obstacles import check_polygon, signed_distance
from ._segments import clear, pack, within_reach

__all__ = ["EDGE_TOL", "Roadmap", "Route", "RouteStatus"]

EDGE_TOL = 1e-6  # [m] node-to-node segments keep at least r + EDGE_TOL from every polygon
_CANDIDATES = 16  # nodes tested for visibility per agent and round, in order of path length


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

    See `jvo.guidance` for the construction and the query rules.

    Args:
        obstacles: sequence of (m_o, 2) float64 CCW convex polygons [m].
        radii: (n,) float64 agent radii [m].
        goals: (n, 2) float64 agent goals [m].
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
        self._packed = pack(self.obstacles)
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
            vis = clear(x[i], x[j], np.full(i.size, r + EDGE_TOL), self._packed)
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
        vis = clear(ga, self._nodes[kk], classes[keys[gk, 0].astype(int)], self._packed)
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
        """(M, 2) float64 [m] roadmap nodes of all radius classes."""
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
        found = ~within_reach(p, self._points[goal], need, self._packed).any(axis=1)  # goal in sight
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
            ok_all = clear(seg_a, seg_b, seg_need, self._packed)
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
        """The route of ``agent`` from ``position`` to its goal (see the rules of `jvo.guidance`).

        Args:
            agent: the agent's index.
            position: (2,) float64 [m] its current position.

        Raises:
            ScenarioError: no such agent.
            StateError: a position that is not a finite (2,) array.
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
        """(m, 2) float64 [m] polyline from ``position`` (2,) [m] to the goal of ``agent``.

        The points of `plan`'s route.
        """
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
