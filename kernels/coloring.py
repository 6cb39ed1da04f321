"""Edge colouring of the springs: first fit in decreasing random priority, in one thread.

Each spring, taken in decreasing priority, gets the smallest colour that neither of its particles has
yet. This is the same colouring as random-priority matching rounds (Luby style: per colour, a spring
whose priority is the largest among the uncoloured candidates at both ends joins, and the rounds
repeat until the colour is a maximal matching): by induction on priority, a spring gets colour c in
both exactly when no higher-priority spring at its ends took c and it could take no smaller colour.
First fit does it in one pass (the rounds visit every spring about six times per colour), so a 1024²
lattice is coloured in a fraction of a second. One thread because the pass is sequential; the host
launches it on the CPU device whatever device the Model is on.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

__all__ = ["BITS_PER_WORD", "first_fit_colours"]

BITS_PER_WORD = wp.constant(31)  # colour bits per int32 word of a particle's used colours (never the sign bit)


@wp.kernel
def first_fit_colours(
    # In:
    pairs_by_priority: wp.array(dtype=wp.vec2i),
    # Scratch:
    used: wp.array2d(dtype=wp.int32),
    # Out:
    colors_by_priority: wp.array(dtype=wp.int32),
):
    """Launch with dim 1. pairs_by_priority (m,): the springs' two distinct particles, highest priority first
    (in that order so that only the particles' sets are read out of order); used (n, words): zeros, each
    particle's colours as bits, ``words * 31`` at least the number of colours (2 * max degree - 1 is always
    enough); colors_by_priority (m,) gets each spring's colour, in the same order."""
    full = int(0x7FFFFFFF)
    m = pairs_by_priority.shape[0]
    k = int(0)
    while k < m:
        a = pairs_by_priority[k][0]
        b = pairs_by_priority[k][1]
        word = int(0)
        colour = int(-1)
        while colour < 0:
            taken = used[a, word] | used[b, word]
            if taken != full:
                bit = int(0)
                while ((taken >> bit) & 1) == 1:
                    bit += 1
                colour = word * BITS_PER_WORD + bit
                used[a, word] = used[a, word] | (1 << bit)
                used[b, word] = used[b, word] | (1 << bit)
            word += 1
        colors_by_priority[k] = colour
        k += 1
