"""The batched NAVSIM simulation matches a plain reference and behaves physically."""

import numpy as np
import torch
from reference_sim import simulate_one

from mapworld.data.world import EmbeddedWorld, WorldConfig
from mapworld.metrics.simulation import HEADING, VX, simulate


def _proposals():
    """Logged expert futures of world samples, some perturbed, with their initial states."""
    world = EmbeddedWorld(WorldConfig(val_size=12), "tiny")
    rng = np.random.default_rng(0)
    props, inits = [], []
    for i in range(12):
        s = world.sample("val", i)
        traj = s["targets"]["trajectory"].astype(np.float64)
        init = s["scene"]["ego_state"].astype(np.float64)
        props.append(traj)
        inits.append(init)
        noisy = traj + rng.normal(0, 0.3, traj.shape) * np.array([1.0, 1.0, 0.05])
        props.append(noisy)
        inits.append(init)
    # degenerate plans, where the least-squares systems are near singular: standing still from
    # rest, and a stop from speed (the tracker's Cholesky solve must equal NAVSIM's pinv there)
    rest = np.zeros(11)
    props += [np.zeros((8, 3)), np.zeros((8, 3))]
    inits += [rest, inits[0]]
    return np.array(props), np.array(inits)


def test_batched_simulation_matches_the_reference():
    props, inits = _proposals()
    ours = simulate(torch.tensor(props), torch.tensor(inits)).numpy()
    for b in range(len(props)):
        ref = simulate_one(props[b], inits[b])
        assert np.allclose(ours[b], ref, atol=1e-6, rtol=0), f"proposal {b}: max diff {np.abs(ours[b] - ref).max()}"


def test_tracking_follows_a_feasible_plan():
    props, inits = _proposals()
    states = simulate(torch.tensor(props[:24:2]), torch.tensor(inits[:24:2])).numpy()
    end_error = np.hypot(states[:, -1, 0] - props[:24:2, -1, 0], states[:, -1, 1] - props[:24:2, -1, 1])
    assert np.median(end_error) < 0.5, f"median end error {np.median(end_error):.2f} m"
    t = np.arange(1, 9) * 0.5
    straight = np.stack([10 * t, np.zeros(8), np.zeros(8)], 1)[None]
    init = np.zeros((1, 11))
    init[0, VX] = 10.0
    s = simulate(torch.tensor(straight), torch.tensor(init)).numpy()[0]
    assert np.abs(s[:, 1]).max() < 1e-6 and abs(s[-1, 0] - 40.0) < 0.2 and np.abs(s[:, HEADING]).max() < 1e-6
    stop = np.zeros((1, 8, 3))
    s = simulate(torch.tensor(stop), torch.tensor(init)).numpy()[0]
    assert s[-1, VX] < 1.0 and s[-1, 0] < 20.0


def test_simulation_equals_navsims_on_a_turning_plan():
    """Known answer measured with navsim v1.1's PDMSimulator (batch_lqr, batch_kinematic_bicycle at 0811876c)
    on a right turn of the world export (token 3f0b23fe430f7987, the logged human): x, y and speed at 1, 2 and 4 s.
    navsim's velocity fit regularises with ``_make_banded_difference_matrix``, which penalises the
    accelerations, not their differences (:func:`mapworld.metrics.simulation.penalty_matrix`); a jerk penalty
    puts this plan 1.4 cm and 0.011 m/s away."""
    plan = torch.tensor([[4.044399, -0.035902, -0.062424], [7.413051, -0.725272, -0.360092],
                         [9.93729, -2.131452, -0.662396], [11.739545, -3.993642, -0.946371],
                         [12.913164, -6.196225, -1.205765], [13.530375, -8.645125, -1.436133],
                         [13.660859, -11.363395, -1.565893], [13.661454, -14.432584, -1.570796]], dtype=torch.float64)
    initial = torch.zeros(1, 11, dtype=torch.float64)
    initial[0, VX], initial[0, 5] = 8.658632278442383, -2.191418409347534
    states = simulate(plan[None], initial)[0]
    navsim = {10: (7.640224, -0.516346, 6.587215), 20: (12.681961, -3.550636, 5.485688),
              40: (13.717389, -14.316039, 5.961931)}
    for k, (x, y, v) in navsim.items():
        assert torch.allclose(states[k, [0, 1, VX]], torch.tensor([x, y, v], dtype=torch.float64), atol=2e-5), k
