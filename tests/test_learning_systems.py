"""The Drake systems around the learning code: encoder, monitor, reward, policies.

Real small diagrams: recorded feature / observation sequences are replayed with
zero-order holds (like the camera's) into the encoder -> monitor / reward chain, and
the online results are compared with the batch learning code on the same frames.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    TrajectorySource,
    ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial

from lfd_drake.learning.baselines import PcaRepresentation
from lfd_drake.learning.dmp import PoseDmp
from lfd_drake.learning.goal_model import ForwardFilter, GoalHMM
from lfd_drake.learning.keyframe_model import KeyframeActionModel
from lfd_drake.learning.representation import ThesisModel, ThesisModelConfig
from lfd_drake.learning.reward import (
    MrpValues,
    episode_return,
    forward_beliefs,
    step_rewards,
)
from lfd_drake.rl.systems import (
    SAMPLE_DELAY,
    AddGoalMonitor,
    HmmMonitor,
    HmmReward,
    LatentEncoder,
)
from lfd_drake.rl.trajectory_sources import (
    DmpTrajectorySource,
    KeyframeTrajectorySource,
)

torch.set_num_threads(1)

PERIOD = 0.1
FEATURES = 128


# --------------------------------------------------------------------------- fixtures


def _progress_latents(n: int, seed: int) -> list[np.ndarray]:
    """3-D latents moving monotonically along a bent curve (a left-to-right skill)."""
    rng = np.random.default_rng(seed)
    seqs = []
    for _ in range(n):
        k = int(rng.integers(15, 23))
        s = np.linspace(0.0, 1.0, k)
        z = np.stack([4 * s, 4 * s**2, np.sin(3 * s)], axis=1)
        seqs.append(z + 0.15 * rng.normal(size=(k, 3)))
    return seqs


@pytest.fixture(scope="module")
def learned():
    """PCA on synthetic 128-D features, a GoalHMM and MRP values on its latents."""
    rng = np.random.default_rng(0)
    mixing = rng.normal(size=(3, FEATURES))
    feats = [
        z @ mixing + 0.01 * rng.normal(size=(len(z), FEATURES))
        for z in _progress_latents(8, seed=1)
    ]
    pca = PcaRepresentation(n_components=3).fit(feats)
    latents = pca.transform_demos(feats)
    goal = GoalHMM(candidates=(4, 5), n_init=1, seed=0).fit(latents)
    values = MrpValues(n_sequences=50, sequence_length=40, n_runs=2, seed=0).fit_hmm(
        goal.hmm_, sorted(goal.terminal_states_)
    )
    return {"features": feats, "pca": pca, "goal": goal, "values": values}


def _replay(builder: DiagramBuilder, rows: np.ndarray) -> TrajectorySource:
    """Rows (T, n) held from t = k * PERIOD, like the camera's zero-order hold."""
    rows = np.atleast_2d(rows)
    times = PERIOD * np.arange(len(rows) + 1)
    samples = np.vstack([rows, rows[-1:]]).T
    return builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, samples))
    )


def _run_chain(learned, features: np.ndarray, observed: np.ndarray, t_end=None):
    """features -> AddGoalMonitor (with reward), simulated over the frames."""
    builder = DiagramBuilder()
    ports = {
        "features": _replay(builder, features).get_output_port(),
        "has_observation": _replay(
            builder, np.asarray(observed, float)[:, None]
        ).get_output_port(),
    }
    out = AddGoalMonitor(
        builder, ports, learned["pca"], learned["goal"], learned["values"], PERIOD
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.Initialize()
    simulator.AdvanceTo(PERIOD * len(features) if t_end is None else t_end)
    context = simulator.get_context()
    out["monitor_context"] = out["monitor"].GetMyContextFromRoot(context)
    out["reward_context"] = out["reward_system"].GetMyContextFromRoot(context)
    out["diagram"], out["simulator"] = diagram, simulator
    return out


def _offline_filter(goal: GoalHMM, z: np.ndarray, observed: np.ndarray):
    ff = ForwardFilter(goal)
    for zt, ok in zip(z, observed, strict=True):
        if ok:
            ff.update(zt)
        else:
            ff.skip()
    return ff


# --------------------------------------------------------------------------- encoder


class _CountingRepresentation:
    def __init__(self, inner):
        self.inner = inner
        self.calls = 0
        self.input_dim_ = inner.input_dim_

    def transform(self, x):
        self.calls += 1
        return self.inner.transform(x)


@pytest.mark.parametrize("method", ["pca", "ours"])
def test_latent_encoder_matches_transform_and_caches(learned, method):
    if method == "pca":
        rep = learned["pca"]
    else:
        cfg = ThesisModelConfig(latent_dim=4, epochs=2, batch_size=None, seed=0)
        acts = [
            np.tile([0, 0, 0, 1.0, 0, 0, 0], (len(x), 1)) for x in learned["features"]
        ]
        rep = ThesisModel(cfg).fit(list(zip(learned["features"], acts, strict=True)))
    dim = 3 if method == "pca" else 4
    assert LatentEncoder(rep).latent_dim == dim  # from the representation
    counting = _CountingRepresentation(rep)
    encoder = LatentEncoder(counting, PERIOD, latent_dim=dim)
    context = encoder.CreateDefaultContext()
    x = learned["features"][0][5]
    encoder.GetInputPort("features").FixValue(context, x)
    encoder.GetInputPort("has_observation").FixValue(context, [1.0])
    latent = encoder.GetOutputPort("latent").Eval(context)
    np.testing.assert_allclose(latent, rep.transform(x[None])[0], atol=1e-12)
    assert encoder.GetOutputPort("latent_valid").Eval(context)[0] == 1.0
    # Cached on the inputs: other times and both outputs reuse one encoding.
    context.SetTime(1.0)
    encoder.GetOutputPort("latent").Eval(context)
    encoder.GetOutputPort("latent_valid").Eval(context)
    assert counting.calls == 1
    # No observation: zeros, invalid, no encoding at all.
    encoder.GetInputPort("has_observation").FixValue(context, [0.0])
    np.testing.assert_array_equal(
        encoder.GetOutputPort("latent").Eval(context), np.zeros(encoder.latent_dim)
    )
    assert encoder.GetOutputPort("latent_valid").Eval(context)[0] == 0.0
    assert counting.calls == 1


# --------------------------------------------------------------------------- monitor


def test_monitor_online_equals_batch(learned):
    goal = learned["goal"]
    x = learned["features"][0]
    z = learned["pca"].transform(x)
    out = _run_chain(learned, x, np.ones(len(x)))
    monitor, mc = out["monitor"], out["monitor_context"]
    assert monitor.GetNumSteps(mc) == len(x) == monitor.GetNumObserved(mc)
    ll = out["log_likelihood"].Eval(mc)[0]
    assert abs(ll - goal.score(z)) < 1e-8
    assert abs(out["normalized_log_likelihood"].Eval(mc)[0] - ll / len(x)) < 1e-12
    ff = _offline_filter(goal, z, np.ones(len(x), bool))
    np.testing.assert_allclose(out["belief"].Eval(mc), ff.belief, atol=1e-10)
    np.testing.assert_allclose(monitor.GetLatents(mc), z, atol=1e-12)
    verdict = monitor.Verdict(mc)
    batch = goal.monitor(z)
    assert verdict.success == batch.success
    assert abs(verdict.log_likelihood - batch.log_likelihood) < 1e-8
    # A training demo: the online rule (filtered MAP state) agrees here.
    assert batch.success
    assert out["success"].Eval(mc)[0] == 1.0
    assert out["map_state"].Eval(mc)[0] in goal.terminal_states_


def test_monitor_no_observation_frames(learned):
    goal = learned["goal"]
    x = learned["features"][1]
    observed = np.ones(len(x), bool)
    observed[[0, 4, 9, 10, len(x) - 2]] = False
    # The perception contract: zeros when there is no observation.
    x = np.where(observed[:, None], x, 0.0)
    z = learned["pca"].transform(x)
    out = _run_chain(learned, x, observed)
    monitor, mc = out["monitor"], out["monitor_context"]
    ff = _offline_filter(goal, z, observed)
    assert monitor.GetNumSteps(mc) == len(x)
    assert monitor.GetNumObserved(mc) == observed.sum() == ff.n_observed
    assert abs(monitor.GetLogLikelihood(mc) - ff.log_likelihood) < 1e-8
    assert (
        abs(out["normalized_log_likelihood"].Eval(mc)[0] - ff.normalized_log_likelihood)
        < 1e-10
    )
    np.testing.assert_allclose(monitor.GetBelief(mc), ff.belief, atol=1e-10)
    # Only the observed latents are kept for the batch verdict.
    np.testing.assert_allclose(monitor.GetLatents(mc), z[observed], atol=1e-12)
    batch = goal.monitor(z[observed])
    assert abs(monitor.Verdict(mc).log_likelihood - batch.log_likelihood) < 1e-8


def test_reversed_sequence_fails(learned):
    x = learned["features"][2]
    forward = _run_chain(learned, x, np.ones(len(x)))
    reverse = _run_chain(learned, x[::-1], np.ones(len(x)))
    fwd = forward["normalized_log_likelihood"].Eval(forward["monitor_context"])[0]
    rev = reverse["normalized_log_likelihood"].Eval(reverse["monitor_context"])[0]
    assert rev < fwd
    assert forward["success"].Eval(forward["monitor_context"])[0] == 1.0
    assert reverse["success"].Eval(reverse["monitor_context"])[0] == 0.0
    assert not reverse["monitor"].Verdict(reverse["monitor_context"]).success


def test_sampling_just_after_camera_ticks_and_reset(learned):
    goal = learned["goal"]
    x = learned["features"][3][:6]
    out = _run_chain(learned, x, np.ones(len(x)), t_end=0.0)
    monitor, sim = out["monitor"], out["simulator"]
    mc = out["monitor_context"]
    # Before the first frame: the prior, nothing seen.
    np.testing.assert_allclose(monitor.GetBelief(mc), goal.hmm_.startprob_)
    assert monitor.GetLogLikelihood(mc) == 0.0
    assert np.isnan(out["normalized_log_likelihood"].Eval(mc)[0])
    assert out["success"].Eval(mc)[0] == 0.0
    assert monitor.Verdict(mc).reason == "no observed frames"
    z = learned["pca"].transform(x)
    for k in range(3):
        # Frame k (held from k * PERIOD) is processed at k * PERIOD + SAMPLE_DELAY.
        sim.AdvanceTo(k * PERIOD + 0.5 * SAMPLE_DELAY)
        assert monitor.GetNumSteps(mc) == k
        sim.AdvanceTo(k * PERIOD + 2 * SAMPLE_DELAY)
        assert monitor.GetNumSteps(mc) == k + 1
        np.testing.assert_allclose(monitor.GetLatents(mc)[-1], z[k], atol=1e-12)
    monitor.Reset(mc)
    out["reward_system"].Reset(out["reward_context"])
    np.testing.assert_allclose(monitor.GetBelief(mc), goal.hmm_.startprob_)
    assert monitor.GetNumSteps(mc) == 0 and monitor.GetLatents(mc).shape == (0, 3)
    assert out["reward_system"].GetReturn(out["reward_context"]) == 0.0
    # A fresh default context is the reset state too.
    fresh = monitor.CreateDefaultContext()
    np.testing.assert_allclose(monitor.GetBelief(fresh), goal.hmm_.startprob_)


@pytest.mark.parametrize("offset", [SAMPLE_DELAY, 0.0])
def test_sampling_offset_behind_a_discrete_zero_order_hold(learned, offset):
    """Behind a camera-like ZeroOrderHold (samples at k * PERIOD) the monitor at
    k * PERIOD + SAMPLE_DELAY sees frame k; at the tick itself it would see the
    frame held from the previous tick (updates at one time read the old state)."""
    x = learned["features"][6][:8]
    builder = DiagramBuilder()
    times = PERIOD * np.arange(len(x))
    signal = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, x.T))
    )
    hold = builder.AddSystem(ZeroOrderHold(PERIOD, FEATURES))
    builder.Connect(signal.get_output_port(), hold.get_input_port())
    encoder = builder.AddSystem(LatentEncoder(learned["pca"], PERIOD))
    monitor = builder.AddSystem(HmmMonitor(learned["goal"], PERIOD, offset))
    observed = builder.AddSystem(ConstantVectorSource([1.0]))
    builder.Connect(hold.get_output_port(), encoder.GetInputPort("features"))
    builder.Connect(observed.get_output_port(), encoder.GetInputPort("has_observation"))
    builder.Connect(encoder.GetOutputPort("latent"), monitor.GetInputPort("latent"))
    builder.Connect(
        encoder.GetOutputPort("latent_valid"), monitor.GetInputPort("latent_valid")
    )
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(PERIOD * (len(x) - 1) + 2 * SAMPLE_DELAY)
    mc = monitor.GetMyContextFromRoot(simulator.get_context())
    got = monitor.GetLatents(mc)
    z = learned["pca"].transform(x)
    assert got.shape == z.shape
    if offset > 0:
        np.testing.assert_allclose(got, z, atol=1e-9)
    else:  # one frame late; the first sample is the hold's initial zeros
        np.testing.assert_allclose(got[1:], z[:-1], atol=1e-9)
        np.testing.assert_allclose(
            got[0], learned["pca"].transform(np.zeros((1, FEATURES)))[0]
        )


# --------------------------------------------------------------------------- reward


def test_reward_online_equals_offline(learned):
    goal, values = learned["goal"], learned["values"]
    x = learned["features"][4]
    observed = np.ones(len(x), bool)
    observed[[2, 3, 11]] = False
    x = np.where(observed[:, None], x, 0.0)
    z = learned["pca"].transform(x)
    out = _run_chain(learned, x, observed)
    rc = out["reward_context"]
    beliefs = forward_beliefs(goal.hmm_, z, observed=observed)
    expected = episode_return(beliefs, values.values_)
    assert abs(out["episode_return"].Eval(rc)[0] - expected) < 1e-9
    last = step_rewards(beliefs, values.values_)[-1]
    assert abs(out["reward"].Eval(rc)[0] - last) < 1e-9
    # The reward's filter and the monitor's agree.
    np.testing.assert_allclose(
        out["reward_system"].GetBelief(rc),
        out["monitor"].GetBelief(out["monitor_context"]),
        atol=1e-14,
    )
    with pytest.raises(ValueError, match="values"):
        HmmReward(goal, np.ones(goal.n_states_ + 1))


def test_monitor_standalone_on_latents(learned):
    """HmmMonitor fed latents directly (no encoder), default period."""
    goal = learned["goal"]
    z = learned["pca"].transform(learned["features"][5])
    builder = DiagramBuilder()
    monitor = builder.AddSystem(HmmMonitor(goal))
    builder.Connect(_replay(builder, z).get_output_port(), monitor.get_input_port(0))
    valid = _replay(builder, np.ones((len(z), 1)))
    builder.Connect(valid.get_output_port(), monitor.GetInputPort("latent_valid"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(PERIOD * len(z))
    mc = monitor.GetMyContextFromRoot(simulator.get_context())
    assert abs(monitor.GetLogLikelihood(mc) - goal.score(z)) < 1e-8


# --------------------------------------------------------------------------- policies


def _pose_path_O(n: int = 60, duration: float = 2.0):
    """A smooth X_OE path (T, 7): down to the lid and along it, hand turning."""
    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    poses = []
    for si in s:
        X = RigidTransform(
            RollPitchYaw(np.pi, 0.2 * si, 0.5 * si),
            [-0.1 + 0.15 * si, 0.02, 0.3 - 0.15 * si],
        )
        poses.append(np.r_[X.translation(), X.rotation().ToQuaternion().wxyz()])
    return t, np.array(poses)


def _max_diff(X: RigidTransform, Y: RigidTransform) -> float:
    return float(np.abs(X.GetAsMatrix4() - Y.GetAsMatrix4()).max())


def _pose(p):
    from pydrake.common.eigen_geometry import Quaternion

    return RigidTransform(Quaternion(p[3:] / np.linalg.norm(p[3:])), p[:3])


X_WO_A = RigidTransform(RollPitchYaw(0.0, 0.0, 1.4), [0.55, 0.05, 0.0])
X_WO_B = RigidTransform(RollPitchYaw(0.0, 0.0, 1.7), [0.48, -0.04, 0.0])


def test_dmp_source_reproduces_rollout_and_switches_in_context():
    t, poses = _pose_path_O()
    dmp = PoseDmp(n_bases=10).fit(t, poses)
    duration, dt = 1.5, 0.01
    source = DmpTrajectorySource(dmp, X_WO_A, duration, dt=dt)
    context = source.CreateDefaultContext()
    port = source.get_output_port()
    ref, _, _ = dmp.rollout(T=duration, dt=dt)
    times = dmp.times(dt=dt, T=duration)
    for k in (0, 17, 75, 120, len(times) - 1):
        context.SetTime(times[k])
        assert _max_diff(port.Eval(context), X_WO_A @ _pose(ref[k])) < 1e-9
    context.SetTime(duration + 1.0)  # held at the end
    assert _max_diff(port.Eval(context), X_WO_A @ _pose(ref[-1])) < 1e-9

    # New parameters through the context: a new rollout, same system.
    theta = dmp.get_params() + np.random.default_rng(0).normal(0, 20.0, (10, 6))
    rollout = source.SetParameters(context, theta)
    new, _, _ = dmp.rollout(T=duration, dt=dt, params=theta)
    np.testing.assert_allclose(rollout.poses_O, new, atol=1e-12)
    context.SetTime(times[60])
    assert _max_diff(port.Eval(context), X_WO_A @ _pose(new[60])) < 1e-9
    assert _max_diff(port.Eval(context), X_WO_A @ _pose(ref[60])) > 1e-4
    # Another object pose: the same rollout mapped again.
    source.SetObjectPose(context, X_WO_B)
    assert _max_diff(port.Eval(context), X_WO_B @ _pose(new[60])) < 1e-9
    # A new goal keeps the context's parameters and object pose.
    goal = poses[-1].copy()
    goal[:3] += [0.03, -0.02, 0.01]
    source.SetParameters(context, goal_pose_O=goal)
    new_goal, _, _ = dmp.rollout(T=duration, dt=dt, params=theta, goal=goal)
    assert _max_diff(port.Eval(context), X_WO_B @ _pose(new_goal[60])) < 1e-9
    # Other contexts are untouched; the caller's DMP too.
    other = source.CreateDefaultContext()
    other.SetTime(times[60])
    assert _max_diff(port.Eval(other), X_WO_A @ _pose(ref[60])) < 1e-9
    np.testing.assert_array_equal(
        dmp.get_params(), PoseDmp(10).fit(t, poses).get_params()
    )


def _keyframe_model():
    rng = np.random.default_rng(3)
    t, path = _pose_path_O(n=5, duration=4.0)
    demos = [path + np.r_[0.003 * rng.normal(size=3), np.zeros(4)] for _ in range(6)]
    times = [t + 0.05 * rng.normal(size=5) * np.r_[0, 1, 1, 1, 1] for _ in range(6)]
    return KeyframeActionModel(n_states=5, seed=0).fit(demos, times)


def test_keyframe_source_most_likely_and_sample():
    model = _keyframe_model()
    theta0 = model.get_params()
    source = KeyframeTrajectorySource(model, X_WO_A, "most_likely")
    context = source.CreateDefaultContext()
    port = source.get_output_port()
    traj = model.generate("most_likely", dt=0.01)
    for k in (0, 50, 150, len(traj.t) - 1):
        context.SetTime(traj.t[k])
        assert _max_diff(port.Eval(context), X_WO_A @ _pose(traj.poses[k])) < 1e-9
    # New keyframe means through the context.
    theta = theta0.copy()
    theta[2, :3] += [0.0, 0.05, 0.02]
    rollout = source.SetParameters(context, theta)
    np.testing.assert_allclose(rollout.theta, theta, atol=1e-12)
    keys = rollout.keyframes
    np.testing.assert_allclose(keys.keyframes[:, :3], theta[keys.states, :3])
    assert 2 in keys.states
    for k in (0, 50, 150, len(rollout.times) - 1):
        context.SetTime(rollout.times[k])
        X = X_WO_A @ _pose(rollout.poses_O[k])
        assert _max_diff(port.Eval(context), X) < 1e-9
    j = int(np.flatnonzero(keys.states == 2)[0])
    k = int(np.argmin(np.abs(rollout.times - keys.keyframe_times[j])))
    context.SetTime(rollout.times[k])
    X_OE = X_WO_A.inverse() @ port.Eval(context)
    np.testing.assert_allclose(X_OE.translation(), theta[2, :3], atol=2e-3)
    assert np.linalg.norm(X_OE.translation() - theta0[2, :3]) > 0.04
    np.testing.assert_array_equal(model.get_params(), theta0)  # caller's model kept

    sampler = KeyframeTrajectorySource(model, X_WO_B, "sample", seed=1)
    sc = sampler.CreateDefaultContext()
    a = sampler.GetRollout(sc).poses_O
    assert sampler.SetParameters(sc, seed=2).seed == 2
    b = sampler.GetRollout(sc).poses_O
    assert a.shape != b.shape or np.abs(a - b).max() > 1e-6
    np.testing.assert_array_equal(sampler.SetParameters(sc, seed=1).poses_O, a)


def test_dmp_source_drives_station(box1_scenario):
    from lfd_drake.sim.station import MakeStation, ResetRobot

    t, poses = _pose_path_O()
    dmp = PoseDmp(n_bases=10).fit(t, poses)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem(
        "station", MakeStation(box1_scenario, include_cameras=False)
    )
    source = DmpTrajectorySource.AddToBuilder(builder, station, dmp, X_WO_A, 0.5)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station_context = station.GetMyMutableContextFromRoot(context)
    X_WE_home = ResetRobot(station, station_context, box1_scenario)
    station.GetInputPort("panda.gripper_width_desired").FixValue(
        station_context, [box1_scenario.robot.initial_gripper_width]
    )
    station.GetInputPort("panda.use_robot_state").FixValue(station_context, False)
    # Start at the robot's pose, move 4 cm in the object frame.
    X_OE_home = X_WO_A.inverse() @ X_WE_home
    goal = RigidTransform(X_OE_home.rotation(), X_OE_home.translation() + [0.04, 0, 0])
    source_context = source.GetMyMutableContextFromRoot(context)
    source.SetParameters(source_context, start_pose_O=X_OE_home, goal_pose_O=goal)
    simulator.AdvanceTo(0.5)
    X_WE = station.GetOutputPort("panda.X_WE").Eval(station_context)
    desired = source.get_output_port().Eval(source_context)
    last = source.GetRollout(source_context).poses_O[-1]
    assert _max_diff(desired, X_WO_A @ _pose(last)) < 1e-9
    moved = np.linalg.norm(X_WE.translation() - X_WE_home.translation())
    assert moved > 0.02
    assert np.linalg.norm(X_WE.translation() - desired.translation()) < 0.02
