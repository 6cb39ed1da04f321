"""Ground contact: a towel dropped flat comes to rest on the table."""

import warp_cloth as wc


def test_towel_dropped_flat_rests_on_the_table():
    table_top = 0.75
    cloth = wc.Cloth.grid(nx=8, ny=8, spacing=0.04, material=wc.materials.SEED_TABLE_I,
                          origin=(0.0, 0.0, table_top + 0.05), plane="xy")
    scene = wc.Scene(cloth, ground=True, ground_height=table_top, ground_friction=0.5)
    sim = wc.Simulator(scene, dt=1.0e-3, strain_limit=0.1, device="cpu")
    result = sim.run(duration=1.0, fps=30)
    z = sim.positions()[:, 2]
    assert z.min() >= table_top - 1.0e-3
    assert z.max() <= table_top + 2.0e-3  # it fell all the way down
    assert result.metrics["max_speed"] < 1.0e-2  # and stays put
    assert result.metrics["lowest_z"] >= table_top - 1.0e-3
