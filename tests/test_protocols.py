"""The typed contracts of lfd_drake.learning.protocols: every representation, goal
model and value class satisfies its Protocol, and ``latent_dim`` is the width that
``transform`` really returns (before any transform has run)."""

import numpy as np
import pytest
import torch

from lfd_drake.learning.baselines import (
    PcaRepresentation,
    UmapRepresentation,
    make_representation,
)
from lfd_drake.learning.domain import DomainAdaptedEncoder
from lfd_drake.learning.goal_model import GoalHMM
from lfd_drake.learning.pcae import PcaeFeatures
from lfd_drake.learning.protocols import (
    FeatureExtractor,
    GoalModel,
    HmmParameters,
    Representation,
    StateValues,
    TrainableRepresentation,
)
from lfd_drake.learning.representation import ThesisModel, ThesisModelConfig
from lfd_drake.learning.reward import MrpValues
from lfd_drake.learning.transfer import skill_transfer_model


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    """A UMAP fit starts numba's OpenMP threads, which resets the thread count
    torch shares with it (1 under the tests' OMP_NUM_THREADS=1, then the number
    of cores): later tests compare numbers computed at torch's own setting."""
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def _demos(n: int = 6, width: int = 10, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        T = int(rng.integers(6, 10))
        s = np.linspace(0, 1, T)[:, None]
        x = np.sin(3 * s + rng.uniform(0, 6, width)) + 0.05 * rng.normal(
            size=(T, width)
        )
        a = np.concatenate([s * np.ones((T, 3)), np.tile([1, 0, 0, 0], (T, 1))], 1)
        out.append((x, a))
    return out


def _thesis(latent_dim: int = 3) -> ThesisModel:
    cfg = ThesisModelConfig(latent_dim=latent_dim, epochs=2, batch_size=None, seed=0)
    return ThesisModel(cfg)


def _fitted(name: str):
    demos = _demos()
    if name == "ours":
        return _thesis(3).fit(demos), 3
    if name == "pca":
        return PcaRepresentation(n_components=4).fit(demos), 4
    if name == "umap":
        return UmapRepresentation(n_components=2, seed=0).fit(demos), 2
    if name == "skill_transfer":
        model = skill_transfer_model(_thesis(5).fit(demos))
        return model.fit(demos), 5
    if name == "domain":
        source = _thesis(3).fit(demos)
        target = [(np.tanh(x[:, :7]), a) for x, a in demos]
        return DomainAdaptedEncoder(source, epochs=3, seed=0).fit(target, demos), 3
    if name == "domain_as_thesis_model":
        adapted, d = _fitted("domain")
        return adapted.to_thesis_model(), d
    raise AssertionError(name)


REPRESENTATIONS = [
    "ours",
    "pca",
    "umap",
    "skill_transfer",
    "domain",
    "domain_as_thesis_model",
]


@pytest.mark.parametrize("name", REPRESENTATIONS)
def test_representation_protocol_and_latent_dim(name):
    rep, expected = _fitted(name)
    assert isinstance(rep, Representation)
    assert rep.latent_dim == expected  # read before any transform of this test
    x = np.zeros((4, rep.input_dim_))
    assert rep.transform(x).shape == (4, rep.latent_dim)
    assert isinstance(rep.latent_dim, int)


@pytest.mark.parametrize(
    ("method", "dim"), [("ours", 3), ("pca", 3), ("umap", 3), ("pca", 5)]
)
def test_trainable_representation_latent_dim_known_before_fit(method, dim):
    rep = make_representation(
        method, latent_dim=dim, **({"epochs": 1} if method == "ours" else {})
    )
    assert isinstance(rep, TrainableRepresentation)
    assert rep.latent_dim == dim
    rep.fit(_demos())
    assert rep.transform(_demos()[0][0]).shape[1] == rep.latent_dim == dim


def test_domain_encoder_is_not_trained_on_plain_demos():
    """The domain encoder encodes like a representation but is fitted on pairs."""
    adapted, _ = _fitted("domain")
    assert isinstance(adapted, Representation)


def test_goal_model_hmm_and_values_protocols():
    rng = np.random.default_rng(0)
    seqs = [
        np.linspace([0.0, 0.0], [1.0, 1.0], 12) + 0.05 * rng.normal(size=(12, 2))
        for _ in range(6)
    ]
    goal = GoalHMM(candidates=(2, 3), n_init=1, seed=0)
    assert not isinstance(goal, GoalModel)  # fitted attributes missing
    goal.fit(seqs)
    assert isinstance(goal, GoalModel)
    assert isinstance(goal.hmm_, HmmParameters)
    assert goal.n_features_ == 2
    values = MrpValues(n_sequences=10, sequence_length=12, n_runs=2, seed=0)
    assert not isinstance(values, StateValues)
    values.fit_hmm(goal.hmm_, sorted(goal.terminal_states_))
    assert isinstance(values, StateValues)
    assert values.values_.shape == (goal.n_states_,)


def test_feature_extractor_protocol():
    assert isinstance(PcaeFeatures(n_points=16), FeatureExtractor)
