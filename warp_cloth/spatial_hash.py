"""The host side of the self-contact search: a spatial hash table (kernels/hashing.py) sized for a
model's particles, the stages that rebuild it each substep, and ``hashed_pairs`` for users' checks.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .kernels import hashing

__all__ = ["SpatialHashTable", "hashed_pairs"]


class SpatialHashTable:
    """A spatial hash over ``particle_count`` particles (``world_particles`` a world) on ``device``.

    Set ``cell_width`` [m] before recording its build; ``table`` is the struct the queries read.
    The slot count is the power of two at or above the particle count (at least 64): with a few
    particles per occupied cell most slots hold one cell.
    """

    def __init__(self, particle_count: int, world_particles: int, cell_width: float, device):
        self.device = wp.get_device(device)
        n = particle_count
        self.count = n
        slots = max(64, 1 << int(np.ceil(np.log2(max(n, 1)))))
        self.table = hashing.SpatialHash()
        self.table.mask = slots - 1
        self.table.world_particles = world_particles
        self.table.slot_start = wp.zeros(slots, dtype=int, device=self.device)
        self.table.slot_end = wp.zeros(slots, dtype=int, device=self.device)
        self.table.cells = wp.zeros(n, dtype=wp.vec3i, device=self.device)
        self.table.points = wp.zeros(n, dtype=wp.vec3, device=self.device)
        # The radix sort needs twice the keys and ids as scratch; the table reads the first half.
        self._keys = wp.zeros(2 * n, dtype=int, device=self.device)
        self._ids = wp.zeros(2 * n, dtype=int, device=self.device)
        self.table.ids = self._ids[:n]
        self.cell_width = cell_width
        self.open_gate = wp.ones(1, dtype=int, device=self.device)
        """[1] = 1: the gate of a build that always runs."""
        if self.device.is_cuda:  # the sort's scratch, allocated now and not inside a captured graph
            wp.utils.radix_sort_pairs(self._keys, self._ids, n)

    @property
    def cell_width(self) -> float:
        return 1.0 / self.table.inv_cell

    @cell_width.setter
    def cell_width(self, width: float) -> None:
        self.table.inv_cell = 1.0 / float(width)

    def build_stages(self, x: wp.array, record, parallel: bool | None = None, gate: wp.array | None = None) -> list:
        """The launches that rebuild the table over positions ``x``, as zero-argument callables
        (``record(kernel, dim, inputs, outputs, device)`` records one launch). ``parallel``: the
        keys + radix sort + ranges build (default on CUDA) instead of the serial counting sort.
        ``gate``: an int array [1]; the launches rebuild only while gate[0] != 0 (default: always)."""
        n, device, table = self.count, self.device, self.table
        if n == 0:
            return []
        gate = self.open_gate if gate is None else gate
        params = [x, table.inv_cell, table.mask, table.world_particles, gate]
        if not (device.is_cuda if parallel is None else parallel):  # serial: no 65536-bucket histogram
            outputs = [self._keys, table.slot_start, table.slot_end, table.ids, table.cells, table.points]
            return [record(hashing.build_spatial_hash_serial, 1, params, outputs, device)]
        keys, ids = self._keys, self._ids
        bits = max(1, int(table.mask).bit_length())
        return [
            record(hashing.clear_slots, table.mask + 1, [gate], [table.slot_start, table.slot_end], device),
            record(hashing.hash_particles, n, params, [keys, ids], device),
            # Slots are below 2^bits: sorting only those bits saves the radix passes above them. With the
            # gate shut the keys are already sorted, and a stable sort leaves them and the ids as they are.
            _named("hash_sort", lambda: wp.utils.radix_sort_pairs(keys, ids, n, end_bit=bits)),
            record(hashing.find_slot_ranges, n, [x, keys, ids, table.inv_cell, n, gate],
                   [table.slot_start, table.slot_end, table.cells, table.points], device),
        ]

    def build(self, x: wp.array, parallel: bool | None = None) -> None:
        """Rebuild the table over ``x`` now."""
        for launch in self.build_stages(x, _launch_now, parallel):
            launch()


def _launch_now(kernel, dim, inputs, outputs, device):
    return lambda: wp.launch(kernel, dim, inputs, outputs, device=device)


def _named(name: str, call):
    """A host call in a recorded plan, with a name for ``Solver.launch_names``."""

    def named():
        call()

    named.launch_name = name
    return named


def hashed_pairs(points, radius: float, device="cpu") -> np.ndarray:
    """All pairs of points closer than ``radius`` [m], through the spatial hash: (m, 2) int, i < j, sorted.

    The same search the self-collision pass runs, exposed for checks and for users' own tools.
    """
    from ._validate import finite_points, positive_float

    x = finite_points("points", points)
    radius = positive_float("radius", radius)
    device = wp.get_device(device)
    n = len(x)
    positions = wp.array(x, dtype=wp.vec3, device=device)
    grid = SpatialHashTable(n, n, 2.0 * radius, device)
    grid.build(positions)
    capacity = max(16 * n, 64)
    while True:
        pairs = wp.zeros(capacity, dtype=wp.vec2i, device=device)
        count = wp.zeros(1, dtype=int, device=device)
        wp.launch(hashing.list_hashed_pairs, dim=n, inputs=[grid.table, positions, radius, capacity],
                  outputs=[pairs, count], device=device)
        found = int(count.numpy()[0])
        if found <= capacity:
            break
        capacity = found
    result = pairs.numpy()[:found].astype(np.int64)
    return result[np.lexsort((result[:, 1], result[:, 0]))]
