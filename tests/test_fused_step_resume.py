"""A fused launch that stops for a list rebuild is resumed by the next launch at the stopped step's
listed contact: equal to the bit to the unfused plan, however the calls of step(n) fall on the stops
(a stop on a call's last step included), with one launch per call plus one per stop."""

import numpy as np
import pytest

import warp_cloth as wc


def _squeezed(fused, calls):
    cloth = wc.Cloth.grid(nx=8, ny=6, spacing=0.04, origin=(0.0, 0.0, 0.4), plane="xz")
    top = [cloth.points["top_left"], cloth.points["top_right"]]
    sim = wc.Simulator(wc.Scene(cloth).pin(top), dt=1e-3, device="cpu", fused_steps=fused, self_collision=True,
                       collision_thickness=0.01)
    sim.set_pin_velocity([top[0]], (0.5, 0.0, 0.0))
    sim.set_pin_velocity([top[1]], (-0.5, 0.0, 0.0))
    for n in calls:
        sim.step(n)
    return sim


@pytest.mark.parametrize("calls", [[1] * 120, [2, 3] * 24, [60, 60]])
def test_resumed_launches_give_the_plans_results_to_the_bit(calls):
    plan = _squeezed(False, calls)
    fused = _squeezed(True, calls)
    np.testing.assert_array_equal(fused.positions(), plan.positions())
    np.testing.assert_array_equal(fused.velocities(), plan.velocities())
    runner = fused.solver.fused
    builds = fused.contacts.neighbour_counts()["builds"]
    assert builds == plan.contacts.neighbour_counts()["builds"]
    assert runner.stops == builds >= 4  # every build, the first included, is a stop and a resume
    assert runner.launches == len(calls) + runner.stops


def test_a_launch_loop_that_stops_making_progress_raises_instead_of_spinning():
    sim = _squeezed(True, [1])
    runner = sim.solver.fused
    launch = runner._launch

    def stuck(state_in, state_out, control, dt):
        run = launch(state_in, state_out, control, dt)

        def stopped_again():
            run()
            runner._progress_host[0] = runner._requested_host[1]  # only the resumed step, if any
            runner._progress_host[1] = 1  # and a stop every launch: no step ever finishes

        return stopped_again

    runner._launch = stuck
    with pytest.raises(RuntimeError, match="made no progress"):
        sim.step(5)
