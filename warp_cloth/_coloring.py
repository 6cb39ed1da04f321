"""Edge colouring on the host: no two springs of one colour share a particle."""

import numpy as np


def color_springs(pairs: np.ndarray, particle_count: int, seed: int = 0) -> np.ndarray:
    """Colour the springs (m, 2) so each colour is a matching; returns colours (m,) int32.

    The colouring of random-priority matching rounds (Luby style), computed as one first-fit pass in
    decreasing priority (kernels.coloring, compiled, on the CPU device): at most 2 * max_degree - 1
    colours. The priorities are a permutation drawn from ``seed``, so a spring set is always coloured
    the same way.
    """
    import warp as wp

    from .kernels.coloring import BITS_PER_WORD, first_fit_colours

    m = len(pairs)
    if m == 0:
        return np.zeros(0, dtype=np.int32)
    pairs = np.ascontiguousarray(pairs, dtype=np.int32)
    priority = np.random.default_rng(seed).permutation(m)
    order = np.empty(m, dtype=np.int32)
    order[m - 1 - priority] = np.arange(m, dtype=np.int32)  # the highest priority first
    max_degree = int(np.bincount(pairs.reshape(-1), minlength=particle_count).max())
    words = -(-(2 * max_degree - 1) // int(BITS_PER_WORD))
    device = "cpu"
    colors_by_priority = wp.empty(m, dtype=wp.int32, device=device)
    wp.launch(first_fit_colours, dim=1, device=device, inputs=[
        wp.array(pairs[order], dtype=wp.vec2i, device=device),
        wp.zeros((particle_count, words), dtype=wp.int32, device=device), colors_by_priority])
    colors = np.empty(m, dtype=np.int32)
    colors[order] = colors_by_priority.numpy()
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
