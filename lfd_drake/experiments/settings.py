"""The experiments' settings, each declared once as a dataclass field.

Two kinds per experiment:

- **Settings** (:class:`MonitoringSettings`, :class:`TransferSettings`,
  :class:`RlSettings`): everything a result depends on. They are stored with each
  record (``to_dict``, or ``dataclasses.asdict`` for RL) and a re-run reuses a
  record only if they match.
- **Runs** (:class:`MonitoringRun`, :class:`TransferRun`, :class:`RlRun`): what to
  run and where (data, output directory, methods, seeds, workers, figures); not
  stored, results do not depend on them.

The command line's options are derived from the fields
(:func:`lfd_drake.cli.options.add_options`): a field with a ``help`` in its
``metadata`` is an option ``--field-name`` (or ``metadata["flag"]``), with its
default, type, ``choices`` and ``metavar``; a ``bool`` field is a switch (a
``--no-...`` flag turns a ``True`` default off). Cheap to import (no torch, no
Drake): the CLI imports it to build its parser.
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Sequence
from typing import Any

from lfd_drake.execution import choose_backend
from lfd_drake.learning.pipeline_settings import (
    CONTRASTIVE_MARGINS,
    DEFAULT_METHODS,
    SPLIT_FRACTIONS,
    GoalModelSettings,
)
from lfd_drake.resources import diagrams_dir

__all__ = [
    "APART_KINDS",
    "DOMAIN_FEATURES",
    "DOMAIN_HMMS",
    "DOMAIN_VERSION",
    "FEATURES",
    "LEGACY_SETTINGS",
    "MODES",
    "MONITORING_LEGACY_SETTINGS",
    "MonitoringRun",
    "MonitoringSettings",
    "OBJECT_HMMS",
    "ReturnStudyRun",
    "RlRun",
    "RlSettings",
    "SOURCE_FEATURES",
    "ScenarioRun",
    "TransferRun",
    "TransferSettings",
    "parse_kinds",
    "RL_LEGACY_SETTINGS",
    "upgrade_monitoring_settings",
    "upgrade_rl_settings",
    "upgrade_stored_settings",
]

#: Demonstration modes (the columns of Table 6.1).
MODES: tuple[str, ...] = ("keyframe", "continuous")
#: Perceptual features an experiment can learn from (thesis 6.2).
#: ``pcae`` is the stored features (the PCAE that recorded them, by default the
#: generic one); ``pcae_generic`` / ``pcae_task`` name a PCAE variant's.
FEATURES: tuple[str, ...] = ("pcae", "vfh", "gasd", "rgb", "pcae_generic", "pcae_task")
#: Features of the transfer experiments' source domain (and of the skill / object
#: settings).
SOURCE_FEATURES = "pcae"
#: Default target domain of the domain setting (thesis 8.3: CNN features of the
#: unsegmented colour image).
DOMAIN_FEATURES = "rgb"
#: Version of the monitoring record layout in results.jsonl.
MONITORING_RECORD_VERSION = 1
#: Fields of the stored settings (``to_dict``) that records written before the
#: field existed lack, with the value those records were computed with:
#: ``contrastive_margin`` (the literal 0.01 of eq. 4.2, the only hinge then).
LEGACY_SETTINGS: dict[str, Any] = {"contrastive_margin": "literal"}
#: The monitoring records' own :data:`LEGACY_SETTINGS`: ``apart_kinds`` (records
#: stored before it existed evaluated every near-miss kind in the standard mix).
MONITORING_LEGACY_SETTINGS: dict[str, Any] = {"apart_kinds": []}
#: The RL records' own: ``keyframe_dwell`` (before it existed keyframes were read
#: mid-motion), ``keyframe_settled_frame`` (no settled frame then) and
#: ``crop_cameras`` (full images).
RL_LEGACY_SETTINGS: dict[str, Any] = {
    "keyframe_dwell": 0.0,
    "keyframe_settled_frame": False,
    "crop_cameras": False,
}
#: Near-miss kinds whose failure the object-centric inputs cannot show (the
#: monitoring experiment's default ``apart_kinds``; ``skill/kind`` or ``kind``):
#: each ends with the articulated part where a success leaves it and fails only
#: because the object's base moved, which neither the PCAE features of the
#: segmented object cloud nor the actions in the perceived object frame show.
#: ``close/pushed_box`` (lid shut, box slid); the drawer's ``dragged`` (open, the
#: cabinet dragged) and ``shoved`` (shut, the cabinet shoved). ``open/pushed_box``
#: stays in the mix: its lid only lifts a little, which the inputs show.
APART_KINDS: tuple[str, ...] = ("close/pushed_box", "dragged", "shoved")
#: Version of the transfer record layout in results.jsonl.
TRANSFER_RECORD_VERSION = 1
#: Goal HMMs of the domain arm: the source HMM unchanged, or one refit on the
#: adapted latents of the limited target-domain training demos.
DOMAIN_HMMS: tuple[str, ...] = ("source", "refit")
#: Goal HMM of the object arm: fitted on the limited target demos' latents
#: (``target``, the default) or on the union's (``combined``).
OBJECT_HMMS: tuple[str, ...] = ("combined", "target")
#: What the skill and object arms' source trains on: ``all`` - every source
#: positive (skill: but the source split's validation quarter, which selects the
#: source model's epoch); ``split`` - the monitoring split's training half (the
#: records stored before the option existed).
SOURCE_TRAINS: tuple[str, ...] = ("all", "split")
#: Version of the domain adaptation (stored in domain records' ``domain_settings``;
#: a re-run refuses records of another version). 1: target std floored at 1e-8 x
#: max, weight decay 1e-5 (records of that code lack ``domain_settings``); 2: std
#: floored at its median, weight decay 1e-2 (DomainAdaptedEncoder's defaults).
DOMAIN_VERSION = 2
#: Significance tests of the transfer effects
#: (:data:`lfd_drake.learning.transfer.SIGNIFICANCE_TESTS`).
TESTS: tuple[str, ...] = ("mannwhitney", "paired", "welch")


def _opt(default: Any, help: str, **metadata: Any) -> Any:
    """A dataclass field that is also a command-line option (see the module
    docstring); ``default=dc.MISSING`` makes it a required option."""
    if default is dc.MISSING:
        return dc.field(metadata={"help": help, **metadata})
    return dc.field(default=default, metadata={"help": help, **metadata})


def upgrade_stored_settings(stored: Any) -> Any:
    """A record's stored settings as today's ``to_dict`` writes them: the
    :data:`LEGACY_SETTINGS` fields it predates filled in with the values it was
    computed with (anything but a dict is returned as it is)."""
    if not isinstance(stored, dict):
        return stored
    return {**LEGACY_SETTINGS, **stored}


def upgrade_rl_settings(stored: Any) -> Any:
    """An RL record's stored settings as ``dataclasses.asdict(RlSettings)`` writes
    them today (:func:`upgrade_stored_settings` and the :data:`RL_LEGACY_SETTINGS`)."""
    stored = upgrade_stored_settings(stored)
    if not isinstance(stored, dict):
        return stored
    return {**RL_LEGACY_SETTINGS, **stored}


def upgrade_monitoring_settings(stored: Any) -> Any:
    """A monitoring record's stored settings as today's
    :meth:`MonitoringSettings.to_dict` writes them (:func:`upgrade_stored_settings`
    and the :data:`MONITORING_LEGACY_SETTINGS`)."""
    stored = upgrade_stored_settings(stored)
    if not isinstance(stored, dict):
        return stored
    return {**MONITORING_LEGACY_SETTINGS, **stored}


def parse_kinds(text: str) -> tuple[str, ...]:
    """``"a, b"`` -> ``("a", "b")``; ``""`` -> ``()`` (``--apart-kinds``)."""
    kinds = tuple(k.strip() for k in str(text).split(",") if k.strip())
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"a near-miss kind is given twice in {text!r}")
    return kinds


# --------------------------------------------------------------------------- settings


@dc.dataclass(frozen=True)
class MonitoringSettings(GoalModelSettings):
    """Settings every monitoring result depends on (stored with each record; a
    re-run reuses a record only if they match): the goal-model training options,
    ``only_agreeing`` and ``apart_kinds``."""

    #: Drop demos whose physics outcome disagreed with their label.
    only_agreeing: bool = _opt(
        False, "drop demos whose physics outcome disagreed with their label"
    )
    #: Near-miss kinds taken out of the standard near-miss mix and evaluated apart
    #: (the same for every method; docs/experiments/monitoring.md, "Near-miss kinds
    #: the inputs cannot show"): the headline accuracies leave them out, their
    #: demos are scored with the same fitted model and thresholds and reported
    #: apart. ``()``: every kind in the mix (records stored before the option
    #: existed).
    apart_kinds: tuple[str, ...] = _opt(
        APART_KINDS,
        "comma-separated near-miss kinds the inputs cannot show: left out of the "
        "headline near-miss mix and reported apart ('' : every kind in the mix)",
        parse=parse_kinds,
        metavar="KIND,...",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        kinds = self.apart_kinds
        if isinstance(kinds, str):
            kinds = parse_kinds(kinds)
        kinds = tuple(kinds)
        if not all(isinstance(k, str) and k for k in kinds):
            raise ValueError(f"apart_kinds must be kind names, got {kinds!r}")
        if len(set(kinds)) != len(kinds):
            raise ValueError(f"apart_kinds has a kind twice: {kinds!r}")
        object.__setattr__(self, "apart_kinds", kinds)

    def to_dict(self) -> dict[str, Any]:
        d = dc.asdict(self)
        d["apart_kinds"] = list(self.apart_kinds)
        d["split"] = list(SPLIT_FRACTIONS)
        d["record_version"] = MONITORING_RECORD_VERSION
        return d


@dc.dataclass(frozen=True)
class TransferSettings(MonitoringSettings):
    """Settings every transfer result depends on (stored with each record; a re-run
    reuses a record only if they match): the monitoring experiment's (training
    epochs, validation period, latent size, HMM restarts, ...) and the transfer
    arms'."""

    #: The monitoring default, but not a transfer option nor in :meth:`to_dict`:
    #: the transfer arms do not read it and evaluate every near-miss kind, as
    #: before the monitoring option existed.
    apart_kinds: tuple[str, ...] = APART_KINDS
    #: Fine-tuning learning rate factor of skill transfer (thesis 8.1: 0.2,
    #: ``lfd_drake.learning.transfer.FINE_TUNE_LR_SCALE``).
    lr_scale: float = _opt(
        0.2, "fine-tuning learning rate factor of skill transfer", positive=True
    )
    #: Goal HMM of the domain arm (one of :data:`DOMAIN_HMMS`). Not in
    #: :meth:`to_dict` (so the other arms' records stay valid); stored in the
    #: domain records' ``domain_settings`` instead.
    domain_hmm: str = _opt(
        "source",
        "goal HMM of --setting domain: the source model's, unchanged (source), or "
        "one refit on the adapted latents of the limited target training demos "
        "(refit)",
        choices=DOMAIN_HMMS,
    )
    #: Goal HMM of the object arm (one of :data:`OBJECT_HMMS`). Not in
    #: :meth:`to_dict` either; stored in the object records' ``object_settings``
    #: (records without it are ``combined``, the default before ``target``).
    object_hmm: str = _opt(
        "target",
        "goal HMM of --setting object: fitted on the limited target demos' latents "
        "(target), or on those of the source + limited target demos the model "
        "trains on (combined)",
        choices=OBJECT_HMMS,
    )
    #: Epochs the skill arm holds the copied Encoder / Decoder fixed before
    #: fine-tuning them (0: the thesis's procedure). Not in :meth:`to_dict`;
    #: stored in the skill records' ``skill_settings`` (records without it: 0).
    freeze_epochs: int = _opt(
        0,
        "--setting skill: hold the copied Encoder and Decoder fixed for the first K "
        "epochs (only the fresh NSP learns), then fine-tune all modules; K >= "
        "--epochs never changes them (0: the thesis's procedure)",
        metavar="K",
    )

    #: The skill and object arms' source training demos (one of
    #: :data:`SOURCE_TRAINS`). Not in :meth:`to_dict`; stored in the arms' own
    #: settings (records without it: ``split``).
    source_train: str = _opt(
        "all",
        "--setting skill / object: the source trains on every source positive "
        "(all; skill keeps the source's validation split for its epoch selection) "
        "or on the monitoring split's training half (split)",
        choices=SOURCE_TRAINS,
    )
    #: Whether the skill arm's copy before fine-tuning is an epoch-selection
    #: candidate (its records' ``best_epoch`` -1 when kept). Not in
    #: :meth:`to_dict`; stored in ``skill_settings`` (records without it: False).
    select_copy: bool = _opt(
        True,
        "--setting skill: leave the copied model before fine-tuning out of the "
        "epoch selection (by default a candidate, best_epoch -1 when kept)",
        flag="--no-select-copy",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.source_train not in SOURCE_TRAINS:
            raise ValueError(
                f"source_train must be one of {SOURCE_TRAINS}, got "
                f"{self.source_train!r}"
            )
        if not self.lr_scale > 0:
            raise ValueError(f"lr_scale must be > 0, got {self.lr_scale}")
        if int(self.freeze_epochs) != self.freeze_epochs or self.freeze_epochs < 0:
            raise ValueError(
                f"freeze_epochs must be a non-negative integer, got "
                f"{self.freeze_epochs}"
            )
        if self.object_hmm not in OBJECT_HMMS:
            raise ValueError(
                f"object_hmm must be one of {OBJECT_HMMS}, got {self.object_hmm!r}"
            )
        if self.domain_hmm not in DOMAIN_HMMS:
            raise ValueError(
                f"domain_hmm must be one of {DOMAIN_HMMS}, got {self.domain_hmm!r}"
            )

    def monitoring(self) -> MonitoringSettings:
        """The monitoring experiment's settings with the same values."""
        return MonitoringSettings(
            **{f.name: getattr(self, f.name) for f in dc.fields(MonitoringSettings)}
        )

    def to_dict(self) -> dict[str, Any]:
        d = {**self.monitoring().to_dict(), "lr_scale": self.lr_scale}
        del d["apart_kinds"]
        d["record_version"] = TRANSFER_RECORD_VERSION
        return d

    def domain_dict(self) -> dict[str, Any]:
        """The domain arm's own settings (its records' ``domain_settings``)."""
        return {"hmm": self.domain_hmm, "version": DOMAIN_VERSION}

    def refits_goal_hmm(self, arm: str) -> bool:
        """Whether ``arm``'s goal HMM (and threshold) is fitted on the limited
        target demos' latents: ``domain`` with ``domain_hmm="refit"``, ``object``
        with ``object_hmm="target"``."""
        return (arm == "domain" and self.domain_hmm == "refit") or (
            arm == "object" and self.object_hmm == "target"
        )

    def object_dict(self) -> dict[str, Any]:
        """The object arm's own settings (its records' ``object_settings``)."""
        return {"hmm": self.object_hmm, "source_train": self.source_train}

    def skill_dict(self) -> dict[str, Any]:
        """The skill arm's own settings (its records' ``skill_settings``)."""
        return {
            "freeze_epochs": int(self.freeze_epochs),
            "source_train": self.source_train,
            "select_copy": bool(self.select_copy),
        }


def _object_scenario(object_name: str) -> str:
    """The object's packaged scenario file, an RL run's default."""
    return str(diagrams_dir() / f"{object_name}.scenario.yaml")


@dc.dataclass(frozen=True)
class RlSettings:
    """Everything an RL run depends on (stored with each result)."""

    object: str = _opt("box1", "object (its diagrams/NAME.scenario.yaml)")
    skill: str = _opt("open", "skill", choices=("open", "close"))
    mode: str = _opt("continuous", "demo mode", choices=("continuous", "keyframe"))
    scenario_file: str = _opt(
        "", "scenario file (default: object's)", flag="--scenario"
    )
    #: Positives recorded when no dataset is given (teacher i % teachers).
    positives: int = _opt(8, "positives to record", min=1)
    teachers: int = 3
    record_seed: int = 0
    #: Demonstrations of the imperfect teacher (the action model's data).
    imperfect_demos: int = _opt(5, "demonstrations of the imperfect teacher")
    #: The teacher style the imperfect teacher is made from ("": "quick" for
    #: continuous demos, short rollouts; "careful" for keyframe demos, whose
    #: rollouts are cheap and whose reward needs more than quick's 4 keyframes).
    imperfect_base: str = ""
    #: Representation / goal model (monitoring experiment's settings).
    epochs: int = _opt(400, "epochs of ours", min=1)
    eval_every: int = 50
    latent_dim: int = 8
    hmm_restarts: int = 3
    #: Ours' contrastive hinge margin in the keyframe mode (as in the monitoring
    #: experiment; runs stored before the option existed used ``literal``).
    contrastive_margin: str = _opt(
        "relative",
        "hinge margin of ours' contrastive loss (keyframe): relative to the ordered "
        "batch's loss, or the literal 0.01 of thesis eq. 4.2",
        choices=CONTRASTIVE_MARGINS,
    )
    #: Action model: DMP bases (None: 20 open / 10 close).
    n_bases: int | None = None
    #: Policy search (lfd_drake.rl.search.RlConfig).
    n_episodes: int = _opt(5, "policy search episodes", flag="--episodes", min=1)
    n_rollouts: int = _opt(6, "rollouts per episode", flag="--rollouts", min=1)
    n_elites: int = 5
    n_greedy: int = _opt(1, "greedy executions per checkpoint", flag="--greedy")
    #: Multiplies the demos' weight covariances (the initial exploration); 2 (std
    #: x 1.41) because a handful of demos of one teacher vary little. None: 2, but
    #: 8 for keyframe close (std x 2.8), whose keyframe variances are a few mm
    #: while the lid-closing sweep end lies about 1.5 cm further: at 2 no rollout
    #: of 30 closed box1's lid, at 8 three did. Keyframe open stays at 2: the hand
    #: lifts the lid by its lip, and at 8 four of 12 initial box1 rollouts lost it
    #: (lid below 1 rad) and none opened it, at 2 one lost it and one opened it
    #: (docs/experiments/rl.md).
    exploration_scale: float | None = _opt(
        None,
        "factor of the initial exploration (default 8 keyframe close, else 2)",
        positive=True,
    )
    #: Keyframe mode's return (``lfd_drake.rl.rollout.KEYFRAME_RETURNS``): the sum
    #: of the keyframes' POMRP rewards (the thesis), their mean, or the last one.
    #: Chosen by the keyframe-return study's ROC AUC of return against success on
    #: stored rollouts (docs/experiments/rl.md, keyframe returns), before any RL
    #: run with it. The sum ranks box1 open backwards (0.37-0.43: it grows with
    #: the number of generated keyframes). With the goal model of all 40 standard
    #: positives the mean and the last both reach 1.00 at rest; with the 8
    #: positives a scenario records the mean falls to 0.62 (0.80 with the settled
    #: frame) while the last reward of the settled frame stays at 1.00 on open
    #: and close (as do its smoothed, floored and fewer-state variants; this one
    #: is the thesis's forward-filtered reward, unmodified).
    keyframe_return: str = _opt(
        "last",
        "keyframe mode's return from the keyframes' rewards",
        choices=("sum", "mean", "last"),
    )
    #: Keyframe mode: the generated path rests this long at each keyframe and the
    #: frame is read at the end of the rest, as the teachers' snapshots are taken
    #: after a pause (0: mid-motion, as runs stored before the option were).
    keyframe_dwell: float = _opt(
        0.5, "keyframe mode: rest at each generated keyframe [s]", min=0.0
    )
    #: Keyframe mode: one more frame read at the end of the settle period, after
    #: the hand has let go (the lid has fallen back or stayed): where the lid ends
    #: up, which the frames at the keyframes, taken while the hand holds it, do
    #: not show. Runs stored before the option lacked it.
    keyframe_settled_frame: bool = _opt(
        True,
        "keyframe mode: no frame at the end of the settle period",
        flag="--no-settled-frame",
    )
    #: The rollouts' cameras render only the window of the scenario's
    #: ``perception_region`` (``lfd_drake.sim.camera_crop``): the window's pixels
    #: are the full image's (the depth within 0.1 mm), the features those of the
    #: full image within a depth-noise draw, and box1's rollouts about a quarter
    #: cheaper (docs/performance.md).
    #: The demonstrations are recorded with the full image either way.
    crop_cameras: bool = _opt(
        False, "rollouts render only the scenario's perception_region window"
    )
    save_rollouts: bool = _opt(False, "replay every rollout")
    html: bool = _opt(True, "no HTML replays", flag="--no-html")

    def __post_init__(self) -> None:
        if self.skill not in ("open", "close"):
            raise ValueError(f"skill must be 'open' or 'close', got {self.skill!r}")
        if self.mode not in ("continuous", "keyframe"):
            raise ValueError(f"mode must be continuous or keyframe, got {self.mode!r}")
        if not self.imperfect_base:
            base = "quick" if self.mode == "continuous" else "careful"
            object.__setattr__(self, "imperfect_base", base)
        if self.exploration_scale is None:
            scale = 8.0 if (self.mode, self.skill) == ("keyframe", "close") else 2.0
            object.__setattr__(self, "exploration_scale", scale)
        if not self.scenario_file:
            object.__setattr__(self, "scenario_file", _object_scenario(self.object))

    @classmethod
    def quick(cls, **overrides: Any) -> RlSettings:
        """A small version (``--quick``): 3 + 3 demos, 40 epochs, 3 episodes x 5.

        Keyframe mode keeps the full goal model (8 positives, 400 epochs): its
        positives cost about 3 s each and training about 10 s, and with 3
        positives and 40 epochs box1 close's return ranked failures (1.00, the
        maximum) above the one success (0.89). It also keeps the 5 imperfect
        demos: the initial policy is the one the initial-policy criterion was
        checked on, and 3 demos of one teacher vary less (no quick rollout of 15
        closed box1's lid)."""
        base: dict[str, Any] = {
            "positives": 3,
            "imperfect_demos": 3,
            "epochs": 40,
            "eval_every": 20,
            "hmm_restarts": 1,
            "n_episodes": 3,
            "n_rollouts": 5,
            "n_elites": 3,
        }
        if overrides.get("mode") == "keyframe":
            for name in (
                "positives",
                "imperfect_demos",
                "epochs",
                "eval_every",
                "hmm_restarts",
            ):
                del base[name]
        base.update(overrides)
        return cls(**base)

    @property
    def task(self) -> str:
        return f"{self.object}_{self.skill}_{self.mode}"

    def with_task(self, object: str, skill: str) -> RlSettings:
        """These settings for another object and skill; a scenario file that was
        the object's own becomes the new object's."""
        own = self.scenario_file == _object_scenario(self.object)
        return dc.replace(
            self,
            object=object,
            skill=skill,
            scenario_file="" if own else self.scenario_file,
        )

    def goal_model(self) -> GoalModelSettings:
        """The goal-model training options of this run."""
        return GoalModelSettings(
            epochs=self.epochs,
            eval_every=self.eval_every,
            latent_dim=self.latent_dim,
            hmm_restarts=self.hmm_restarts,
            contrastive_margin=self.contrastive_margin,
        )


# --------------------------------------------------------------------------- runs


@dc.dataclass(frozen=True, kw_only=True)
class Execution:
    """Where jobs run (:func:`lfd_drake.execution.run_jobs`); results do not
    depend on it."""

    workers: int = _opt(
        1,
        "parallel worker processes",
        flag=("--workers", "--jobs"),
        metavar="N",
        min=1,
    )
    backend: str | None = _opt(
        None,
        "where jobs run (default: local if --workers > 1, ray with --address, else "
        "serial)",
        choices=("serial", "local", "ray"),
    )
    address: str | None = _opt(
        None, "Ray cluster (ray backend)", metavar="auto|HOST:PORT"
    )

    def execution(self) -> dict[str, Any]:
        """``backend`` (chosen), ``workers``, ``address`` for ``run_jobs``."""
        return {
            "backend": choose_backend(self.backend, int(self.workers), self.address),
            "workers": int(self.workers),
            "address": self.address,
        }


@dc.dataclass(frozen=True, kw_only=True)
class MonitoringRun(Execution):
    """What the monitoring experiment runs and where (not stored)."""

    data: str = _opt(dc.MISSING, "dataset directory", metavar="DIR")
    out: str = _opt(dc.MISSING, "output directory", metavar="OUT")
    methods: str | Sequence[str] = _opt(
        ",".join(DEFAULT_METHODS),
        "comma-separated: ours, pca, umap, ours:<ablation>",
    )
    seeds: int | Sequence[int] = _opt(20, "number of seeds", min=1)
    first_seed: int = _opt(0, "first seed")
    sets: str | Sequence[str] | None = _opt(
        None, "comma-separated task names (default: all)"
    )
    ablation: bool = _opt(False, "add the ablation variants of ours")
    features: str = _opt(
        "pcae",
        "perceptual features (thesis 6.2); vfh / gasd / rgb / pcae_task / "
        "pcae_generic need `lfd-drake dataset features DIR` first (not the variant "
        "that recorded the dataset)",
        choices=FEATURES,
    )
    force: bool = _opt(False, "recompute finished (task, method, seed)")
    plot_latent: bool = _opt(False, "also Figure 6.5")
    plots: bool = _opt(True, "write no figures", flag="--no-plots")


@dc.dataclass(frozen=True, kw_only=True)
class TransferRun(Execution):
    """What the transfer experiment runs and where (not stored)."""

    setting: str | Sequence[str] = _opt(
        "skill", "skill, object or domain, or several comma-separated"
    )
    data: str = _opt(dc.MISSING, "dataset directory", metavar="DIR")
    out: str = _opt(dc.MISSING, "output directory", metavar="OUT")
    limits: str | Sequence[int | str | None] = _opt(
        "all,10,5,2", "target training positives: 'all' or counts"
    )
    seeds: int | Sequence[int] = _opt(20, "number of seeds", min=1)
    first_seed: int = _opt(0, "first seed")
    sets: str | Sequence[str] | None = _opt(
        None, "comma-separated task names (default: all)"
    )
    modes: str | Sequence[str] | None = _opt(
        None, "keyframe and/or continuous (default: both)", flag="--mode"
    )
    domain_features: str = _opt(
        DOMAIN_FEATURES,
        "target domain of --setting domain: a kind of `lfd-drake dataset features`",
    )
    test: str = _opt("welch", "significance test over seeds", choices=TESTS)
    alpha: float = _opt(0.05, "significance level", positive=True, max=1)
    force: bool = _opt(False, "recompute finished records")
    summary_only: bool = _opt(
        False, "run nothing: summarise the records in OUT so far (also during a run)"
    )
    plots: bool = _opt(True, "write no figures", flag="--no-plots")


@dc.dataclass(frozen=True, kw_only=True)
class RlRun(Execution):
    """What the RL experiment runs and where (not stored)."""

    out: str = _opt(dc.MISSING, "output directory", metavar="OUT")
    methods: str | Sequence[str] = _opt("ours,pca,umap", "comma-separated methods")
    runs: int = _opt(3, "runs per method (seeds)", min=1)
    first_seed: int = _opt(0, "first seed")
    data: str | None = _opt(None, "dataset with positives", metavar="DIR")
    rollout_workers: int = _opt(
        1,
        "each episode's rollouts in N local processes (the same results)",
        metavar="N",
        min=1,
    )
    plots: bool = _opt(True, "write no figures", flag="--no-plots")
    #: Several experiments in one command, one panel of the figures each (thesis
    #: Figure 7.5: ``--objects box1,box2``; 7.3: ``--skills close,open``): each in
    #: ``OUT/{object}_{skill}``, the combined summary, table and figures in OUT.
    objects: str = _opt("", "comma-separated objects, one experiment each")
    skills: str = _opt("", "comma-separated skills, one experiment each")

    def panels(self, settings: RlSettings) -> list[tuple[str, str]]:
        """The ``(object, skill)`` pairs to run (``[]``: ``settings``' own only)."""
        if not (self.objects or self.skills):
            return []
        objects = [o for o in self.objects.split(",") if o] or [settings.object]
        skills = [k for k in self.skills.split(",") if k] or [settings.skill]
        for k in skills:
            if k not in ("open", "close"):
                raise ValueError(f"--skills: {k!r} is not 'open' or 'close'")
        return [(o, k) for o in objects for k in skills]


@dc.dataclass(frozen=True, kw_only=True)
class InitialPolicyRun(Execution):
    """What the initial-policy check executes and where
    (:mod:`lfd_drake.experiments.initial_policy`)."""

    out: str = _opt(dc.MISSING, "output directory", metavar="OUT")
    data: str = _opt(dc.MISSING, "dataset with the task's positives", metavar="DIR")
    draws: int = _opt(20, "draws of the initial exploration", min=1)
    sweep: str = _opt(
        "",
        "where the imperfect teacher's sweep ends [rad] (default: RL's)",
        metavar="LO,HI",
    )
    seed: int = _opt(0, "seed of the exploration and the poses")

    def sweep_to(self) -> tuple[float, float] | None:
        """``--sweep`` as ``(lo, hi)``; None when not given."""
        if not self.sweep:
            return None
        try:
            lo, hi = (float(v) for v in self.sweep.split(","))
        except ValueError:
            raise ValueError(
                f"--sweep: not two comma-separated angles LO,HI: {self.sweep!r}"
            ) from None
        if not lo <= hi:
            raise ValueError(f"--sweep: LO {lo} is above HI {hi}")
        return lo, hi


@dc.dataclass(frozen=True, kw_only=True)
class ReturnStudyRun(Execution):
    """What the keyframe-return study records and where
    (:mod:`lfd_drake.experiments.keyframe_returns`)."""

    out: str = _opt(dc.MISSING, "output directory", metavar="OUT")
    data: str = _opt(dc.MISSING, "dataset with the task's positives", metavar="DIR")
    method: str = _opt("ours", "goal model", choices=("ours", "pca", "umap"))
    seed: int = _opt(0, "seed of the goal model, exploration and poses")
    per_source: int = _opt(
        12, "rollouts per action model (imperfect, teacher)", metavar="N", min=2
    )
    dwells: str = _opt(
        "0,0.5", "rest at each keyframe [s], one rollout set each", metavar="D,D"
    )
    goal_model: str = _opt(
        "",
        "score with this saved goal model (e.g. a scenario's OUT/rl/goal_model) "
        "instead of one trained on the dataset's positives",
        metavar="DIR",
    )


@dc.dataclass(frozen=True, kw_only=True)
class ScenarioRun:
    """What a skill scenario (``scenarios/open_box.py``) runs and where (not
    stored; its summary holds the seed)."""

    out: str = _opt("", "output directory (default out/SKILL_box)", metavar="OUT")
    method: str = _opt("ours", "goal model", choices=("ours", "pca", "umap"))
    seed: int = _opt(0, "seed of the run")
    data: str | None = _opt(None, "dataset with positives", metavar="DIR")
    meshcat: bool = _opt(False, "show it live")
    overwrite: bool = _opt(
        False, "start over: replace OUT's earlier summary and RL state"
    )
    scripted: bool = _opt(
        False, "only the scripted reference motion (no learning; a station check)"
    )
    rollout_workers: int = _opt(
        1,
        "each episode's rollouts in N local processes (the same results)",
        metavar="N",
        min=1,
    )
