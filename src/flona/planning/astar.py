"""A* shortest paths on 8-connected occupancy grids."""

from __future__ import annotations

import heapq
import math

import numpy as np

SQRT2 = math.sqrt(2.0)


def astar(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> np.ndarray | None:
    """Shortest 8-connected path of free cells from ``start`` to ``goal`` ([row, col]).

    Diagonal moves may not cut the corner of an occupied cell. Returns (N, 2) int cells including
    both ends, or None if the goal cannot be reached. Heuristic: octile distance (admissible).
    """
    h, w = free.shape
    for name, (r, c) in (("start", start), ("goal", goal)):
        if not (0 <= r < h and 0 <= c < w) or not free[r, c]:
            raise ValueError(f"A* {name} {(r, c)} is not a free cell of the {h}x{w} grid")
    # padded flat grid: neighbours never fall off the edge
    pw = w + 2
    grid = np.zeros((h + 2, pw), bool)
    grid[1:-1, 1:-1] = free
    cells = grid.ravel().tolist()
    s, g = (start[0] + 1) * pw + start[1] + 1, (goal[0] + 1) * pw + goal[1] + 1
    gr, gc = divmod(g, pw)
    straight = ((1, 1.0), (-1, 1.0), (pw, 1.0), (-pw, 1.0))
    diagonal = ((pw + 1, pw, 1), (pw - 1, pw, -1), (-pw + 1, -pw, 1), (-pw - 1, -pw, -1))
    cost = {s: 0.0}
    came = {s: -1}
    heap = [(0.0, 0.0, s)]
    closed = set()
    while heap:
        _, gcost, cur = heapq.heappop(heap)
        if cur == g:
            break
        if cur in closed:
            continue
        closed.add(cur)
        moves = [(cur + d, step) for d, step in straight if cells[cur + d]]
        moves += [(cur + d, SQRT2) for d, a, b in diagonal if cells[cur + d] and cells[cur + a] and cells[cur + b]]
        for nxt, step in moves:
            new = gcost + step
            if new < cost.get(nxt, math.inf):
                cost[nxt] = new
                came[nxt] = cur
                r, c = divmod(nxt, pw)
                dr, dc = abs(r - gr), abs(c - gc)
                heapq.heappush(heap, (new + max(dr, dc) + (SQRT2 - 1) * min(dr, dc), new, nxt))
    if g not in came:
        return None
    path = []
    cur = g
    while cur != -1:
        path.append(divmod(cur, pw))
        cur = came[cur]
    return np.array(path[::-1], dtype=np.int64) - 1
