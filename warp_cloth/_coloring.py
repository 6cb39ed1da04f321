"""Edge colouring on the host: no two springs of one colour share a particle."""

import numpy as np


def color_springs(pairs: np.ndarray, particle_count: int, seed: int = 0) -> np.ndarray:
    """Colour the springs (m, 2) so each colour is a matching; returns colours (m,) int32.

    Each colour is a maximal matching found by random-priority rounds (Luby style), vectorised with
    numpy, so it stays fast for millions of springs; it uses at most 2 * max_degree - 1 colours.
    """
    m = len(pairs)
    colors = np.full(m, -1, dtype=np.int32)
    priority = np.random.default_rng(seed).permutation(m).astype(np.int64)
    remaining = np.arange(m)
    color = 0
    while remaining.size:
        free = np.ones(particle_count, dtype=bool)
        candidates = remaining
        while candidates.size:
            a, b = pairs[candidates, 0], pairs[candidates, 1]
            p = priority[candidates]
            best = np.full(particle_count, -1, dtype=np.int64)
            np.maximum.at(best, a, p)
            np.maximum.at(best, b, p)
            chosen = (best[a] == p) & (best[b] == p)
            picked = candidates[chosen]
            colors[picked] = color
            free[pairs[picked, 0]] = False
            free[pairs[picked, 1]] = False
            rest = candidates[~chosen]
            candidates = rest[free[pairs[rest, 0]] & free[pairs[rest, 1]]]
        remaining = remaining[colors[remaining] < 0]
        color += 1
    return colors


def interleave_by_colour(per_world: list) -> tuple:
    """Several worlds' springs ordered colour by colour and, within a colour, world by world.

    ``per_world``: for each world, (global spring rows, their colours). Returns ``(rows, starts)``:
    colour c's rows are ``rows[starts[c]:starts[c + 1]]``. A serial sweep in this order treats each
    world's springs in the order a lone run of that world would.
    """
    colour_count = max((int(c.max()) + 1 for _, c in per_world if c.size), default=0)
    ordered, starts = [], [0]
    for colour in range(colour_count):
        for rows, colours in per_world:
            ordered.append(rows[colours == colour])
        starts.append(starts[-1] + sum(len(o) for o in ordered[-len(per_world):]))
    return (np.concatenate(ordered) if ordered else np.zeros(0, dtype=np.int64)), starts
