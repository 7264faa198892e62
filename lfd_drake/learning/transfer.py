"""Transfer learning with the thesis model (thesis chapter 8). No Drake here.

Two procedures reuse what was learned on a *source* task (an object-skill set) for a
*target* task with few demonstrations:

* **Skill transfer** (same object, different skill; thesis 8.1):
  :func:`skill_transfer_model` pre-trains nothing itself; given a fitted source
  :class:`~lfd_drake.learning.representation.ThesisModel` it returns a new model
  with the source's Encoder and Decoder (and input standardization) copied and a
  freshly initialised next-state predictor, whose ``fit`` fine-tunes all modules on
  the target demos at ``lr_scale`` (0.2, :data:`FINE_TUNE_LR_SCALE`) times the
  learning rate. (It is :meth:`ThesisModel.from_pretrained_modules`, with the
  thesis's rate as the default.)
* **Object transfer** (same skill, different object; thesis 8.2):
  :func:`object_transfer_demos` is the union of the source's and the (limited)
  target's training demos; the model is trained on it from scratch.

:func:`limit_demos` takes the first ``limit`` demos of a list (the target data
limit), :func:`compare_accuracies` decides whether transfer had a significant effect
on the accuracies over seeds, and :func:`count_effects` counts pairs per effect
(thesis Tables 8.1 / 8.2). The thesis does not name the test behind "significant";
the default here is Welch's two-sided t-test at p < 0.05.
"""

from __future__ import annotations

import dataclasses as dc
import math
import warnings
from collections.abc import Iterable, Sequence
from typing import Any, TypeVar

import numpy as np

from lfd_drake.learning.representation import ThesisModel, ThesisModelConfig

__all__ = [
    "EFFECTS",
    "FINE_TUNE_LR_SCALE",
    "SIGNIFICANCE_TESTS",
    "EffectTest",
    "compare_accuracies",
    "count_effects",
    "detectable_difference",
    "sign_test",
    "format_limit",
    "limit_demos",
    "object_transfer_demos",
    "parse_limits",
    "skill_transfer_model",
]

#: Fine-tuning learning rate factor of skill transfer (thesis 8.1: 0.2x).
FINE_TUNE_LR_SCALE = 0.2

#: Tests :func:`compare_accuracies` knows, with the name used in tables.
SIGNIFICANCE_TESTS: dict[str, str] = {
    "welch": "Welch's t-test (two-sided, unequal variances)",
    "mannwhitney": "Mann-Whitney U test (two-sided)",
    "paired": "paired t-test over shared seeds (two-sided)",
}

#: Power at which :func:`detectable_difference` gives the smallest detectable effect.
DETECTION_POWER = 0.8

#: Effect labels, in table order.
EFFECTS: tuple[str, ...] = ("positive", "negative", "none")

T = TypeVar("T")


def skill_transfer_model(
    source: ThesisModel,
    config: ThesisModelConfig | None = None,
    lr_scale: float = FINE_TUNE_LR_SCALE,
    freeze_epochs: int = 0,
    select_copy: bool = True,
) -> ThesisModel:
    """A new :class:`ThesisModel` for the target skill with ``source``'s Encoder and
    Decoder copied, a fresh NSP, and ``config.lr * lr_scale`` as its learning rate
    (thesis 8.1). ``config`` (default: the source's) sets the target's mode, seed,
    epochs, ...; its latent and encoder / decoder sizes must match the source's.
    Call ``fit`` on the target demos to fine-tune; ``freeze_epochs`` holds the copied
    modules fixed for that many epochs of it first (0: the thesis's procedure);
    ``select_copy``: the copy before fine-tuning is an epoch-selection candidate
    (``best_epoch_ == -1`` when it is kept)."""
    if not isinstance(source, ThesisModel):
        raise TypeError(
            f"skill transfer needs a fitted ThesisModel source, got "
            f"{type(source).__name__}"
        )
    return ThesisModel.from_pretrained_modules(
        source,
        config,
        lr_scale=lr_scale,
        freeze_epochs=freeze_epochs,
        select_copy=select_copy,
    )


def object_transfer_demos(source: Sequence[T], target: Sequence[T]) -> list[T]:
    """The training set of object transfer (thesis 8.2): the source's demos followed
    by the target's."""
    if len(target) == 0:
        raise ValueError("object transfer needs at least one target demonstration")
    return [*source, *target]


def parse_limits(text: str | Iterable[int | str | None]) -> list[int | None]:
    """Target data limits from ``"all,10,5,2"`` (or a list): ``None`` for ``all`` /
    ``-``, else a positive int. Order kept, duplicates dropped."""
    items = text.split(",") if isinstance(text, str) else list(text)
    out: list[int | None] = []
    for item in items:
        if item is None:
            lim = None
        else:
            s = str(item).strip().lower()
            if not s:
                continue
            if s in ("all", "-", "none"):
                lim = None
            else:
                try:
                    lim = int(s)
                except ValueError:
                    raise ValueError(
                        f"bad limit {item!r}: expected 'all' or a positive integer"
                    ) from None
                if lim < 1:
                    raise ValueError(f"bad limit {item!r}: must be >= 1")
        if lim not in out:
            out.append(lim)
    if not out:
        raise ValueError("no target data limits given")
    return out


def format_limit(limit: int | None) -> str:
    """``"all"`` or the number."""
    return "all" if limit is None else str(int(limit))


def limit_demos(demos: Sequence[T], limit: int | None) -> list[T]:
    """The first ``limit`` demos (all of them for ``None`` or a limit above their
    count). Callers pass the demos in a seeded random order, so the sets of the
    limits are nested (2 of 5 of 10 of all)."""
    if limit is None:
        return list(demos)
    if int(limit) < 1:
        raise ValueError(f"limit must be >= 1 or None, got {limit}")
    return list(demos[: int(limit)])


# --------------------------------------------------------------------------- stats


@dc.dataclass(frozen=True)
class EffectTest:
    """Outcome of :func:`compare_accuracies`.

    ``effect``: ``"positive"`` (with transfer significantly higher), ``"negative"``
    (significantly lower) or ``"none"``; ``p_value`` of the two-sided test (``None``
    when it cannot be computed: fewer than 2 values on a side); ``diff`` = mean with
    - mean without.
    """

    effect: str
    p_value: float | None
    statistic: float | None
    diff: float
    mean_with: float
    mean_without: float
    n_with: int
    n_without: int
    test: str
    alpha: float

    def to_dict(self) -> dict[str, Any]:
        return dc.asdict(self)


def compare_accuracies(
    with_transfer: Sequence[float],
    without_transfer: Sequence[float],
    test: str = "welch",
    alpha: float = 0.05,
) -> EffectTest:
    """Whether transfer changed the accuracy significantly (two-sided, ``p <
    alpha``), and in which direction.

    ``test``: ``"welch"`` (Welch's t-test), ``"mannwhitney"`` (Mann-Whitney U) or
    ``"paired"`` (paired t-test; the two sequences must be aligned by seed). When
    both sides have zero spread, the t-tests are undefined: the difference is then
    taken as significant exactly when the means differ (p = 0, else 1).
    """
    from scipy import stats

    _check_test(test)
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    a = np.asarray(with_transfer, dtype=np.float64)
    b = np.asarray(without_transfer, dtype=np.float64)
    if a.size == 0 or b.size == 0:
        raise ValueError("compare_accuracies needs values on both sides")
    if test == "paired":
        _check_paired(a, b)
    diff = float(a.mean() - b.mean())
    p: float | None
    stat: float | None
    if min(a.size, b.size) < 2:
        p, stat = None, None
    elif test != "mannwhitney" and _no_spread(a, b, paired=test == "paired"):
        p = 0.0 if abs(diff) > 1e-12 else 1.0
        stat = math.copysign(math.inf, diff) if p == 0.0 else 0.0
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            if test == "welch":
                r = stats.ttest_ind(a, b, equal_var=False)
            elif test == "paired":
                r = stats.ttest_rel(a, b)
            else:
                r = stats.mannwhitneyu(a, b, alternative="two-sided")
        p, stat = float(r.pvalue), float(r.statistic)
        if not math.isfinite(p):
            p = 1.0
    if p is not None and p < alpha and diff != 0.0:
        effect = "positive" if diff > 0 else "negative"
    else:
        effect = "none"
    return EffectTest(
        effect=effect,
        p_value=p,
        statistic=stat,
        diff=diff,
        mean_with=float(a.mean()),
        mean_without=float(b.mean()),
        n_with=int(a.size),
        n_without=int(b.size),
        test=test,
        alpha=float(alpha),
    )


def detectable_difference(
    with_transfer: Sequence[float],
    without_transfer: Sequence[float],
    test: str = "welch",
    alpha: float = 0.05,
    power: float = DETECTION_POWER,
) -> float | None:
    """The smallest true difference of the means that ``test`` (two-sided, at
    ``alpha``) finds significant with probability ``power``, for the spreads and
    numbers of seeds observed: the sensitivity of a pair's test (the noncentral t
    distribution, standard deviations with ``ddof = 1``; Welch's degrees of
    freedom for ``"welch"``, the seed-wise differences for ``"paired"``). It says
    which effects the seeds can resolve, not how large the true effect is.

    ``None`` for ``"mannwhitney"``, fewer than 2 values on a side, or no spread."""
    from scipy import optimize, stats

    _check_test(test)
    if not 0.0 < alpha < power < 1.0:
        raise ValueError(f"need 0 < alpha < power < 1, got {alpha} and {power}")
    a = np.asarray(with_transfer, dtype=np.float64)
    b = np.asarray(without_transfer, dtype=np.float64)
    if test == "mannwhitney" or min(a.size, b.size) < 2:
        return None
    if test == "paired":
        _check_paired(a, b)
    if _no_spread(a, b, paired=test == "paired"):
        return None
    if test == "paired":
        se = float(np.std(a - b, ddof=1)) / math.sqrt(a.size)
        df = a.size - 1.0
    else:
        va, vb = np.var(a, ddof=1) / a.size, np.var(b, ddof=1) / b.size
        se = math.sqrt(va + vb)
        df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    t_crit = float(stats.t.ppf(1.0 - alpha / 2.0, df))

    def shortfall(d: float) -> float:
        nc = d / se
        # The far tail (a significant difference of the wrong sign) is tiny where
        # scipy's noncentral t gives NaN for it.
        wrong_sign = float(np.nan_to_num(stats.nct.cdf(-t_crit, df, nc)))
        return float(stats.nct.sf(t_crit, df, nc)) + wrong_sign - power

    hi = se
    while shortfall(hi) < 0.0:
        hi *= 2.0
    return float(optimize.brentq(shortfall, 0.0, hi, xtol=1e-9 * se))


def sign_test(differences: Iterable[float]) -> dict[str, Any]:
    """Across pairs: how many ``differences`` (with minus without transfer) are
    above / below zero / ties, and the two-sided sign (binomial) test's p-value that
    higher and lower are equally likely (ties left out; ``None`` when all tie)."""
    from scipy import stats

    d = np.asarray(list(differences), dtype=np.float64)
    higher = int(np.sum(d > 1e-12))
    lower = int(np.sum(d < -1e-12))
    n = higher + lower
    return {
        "higher": higher,
        "lower": lower,
        "ties": int(d.size - n),
        "p_value": float(stats.binomtest(higher, n).pvalue) if n else None,
    }


def _check_test(test: str) -> None:
    if test not in SIGNIFICANCE_TESTS:
        raise ValueError(
            f"unknown test {test!r}; expected one of {sorted(SIGNIFICANCE_TESTS)}"
        )


def _check_paired(a: np.ndarray, b: np.ndarray) -> None:
    if a.size != b.size:
        raise ValueError(
            f"paired test needs as many values with as without transfer; got "
            f"{a.size} and {b.size}"
        )


def _no_spread(a: np.ndarray, b: np.ndarray, paired: bool) -> bool:
    if paired:
        return bool(np.ptp(a - b) <= 1e-12)
    return bool(np.ptp(a) <= 1e-12 and np.ptp(b) <= 1e-12)


def count_effects(tests: Iterable[EffectTest | dict[str, Any]]) -> dict[str, int]:
    """Counts of ``positive`` / ``negative`` / ``none`` effects (Tables 8.1 / 8.2)."""
    counts = dict.fromkeys(EFFECTS, 0)
    for t in tests:
        effect = t["effect"] if isinstance(t, dict) else t.effect
        if effect not in counts:
            raise ValueError(f"unknown effect {effect!r}")
        counts[effect] += 1
    return counts
