"""Transfer learning (thesis chapter 8): skill transfer copies Encoder + Decoder and
fine-tunes at 0.2x the rate, object transfer trains on the union, and the
``experiment transfer`` runner on a small synthetic dataset.

The dataset has three keyframe sets: box1 open, box1 close and box2 open. Their
128-D features follow a latent progress s through a fixed random linear map per
object (box2's map is box1's plus a perturbation); open goes s = 0 -> 1, close
1 -> 0 through the same object states; near-misses stop halfway or turn back
(the synthetic demos of the monitoring experiment's tests).
"""

from __future__ import annotations

import dataclasses as dc
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from test_experiment_monitoring import progress_demo

from lfd_drake.cli import build_parser
from lfd_drake.cli.options import run_handler
from lfd_drake.data.store import DemoSet
from lfd_drake.experiments.monitoring import JobSpec, run_job
from lfd_drake.experiments.runner import RESULTS_FILE
from lfd_drake.experiments.settings import (
    TESTS,
    MonitoringSettings,
    TransferRun,
    TransferSettings,
)
from lfd_drake.experiments.tasks import load_tasks
from lfd_drake.experiments.transfer import run_transfer
from lfd_drake.experiments.transfer_jobs import (
    TransferJob,
    limited_indices,
    make_pairs,
    pretrain_source,
    run_transfer_job,
    target_split,
)
from lfd_drake.learning.pipeline_settings import split_indices
from lfd_drake.learning.representation import ThesisModel, ThesisModelConfig
from lfd_drake.learning.transfer import (
    FINE_TUNE_LR_SCALE,
    SIGNIFICANCE_TESTS,
    compare_accuracies,
    count_effects,
    detectable_difference,
    limit_demos,
    object_transfer_demos,
    parse_limits,
    sign_test,
    skill_transfer_model,
)

EPOCHS = 20
EVAL_EVERY = 10
SETTINGS = {"epochs": EPOCHS, "eval_every": EVAL_EVERY, "hmm_restarts": 1}
N_POS = 8
N_NM = 4
SETS = (("box1", "open"), ("box1", "close"), ("box2", "open"))


def _transfer(data_dir: Path, setting: str, limits: str, **kw) -> dict:
    """:func:`run_transfer` with the fields of its settings and run as keywords."""
    names = {f.name for f in dc.fields(TransferSettings)}
    settings = TransferSettings(**{k: v for k, v in kw.items() if k in names})
    rest = {k: v for k, v in kw.items() if k not in names}
    run = TransferRun(data=data_dir, setting=setting, limits=limits, **rest)
    return run_transfer(settings, run)


def make_dataset(directory: Path) -> Path:
    """The three synthetic keyframe sets under ``directory``."""
    w_box1 = np.random.default_rng(7).normal(size=(4, 128))
    maps = {"box1": w_box1, "box2": w_box1 + 0.3 * np.random.default_rng(8).normal(
        size=(4, 128))}  # fmt: skip
    for k, (obj, skill) in enumerate(SETS):
        rng = np.random.default_rng(200 + k)
        demos = []
        for i in range(N_POS + N_NM):
            T = int(rng.integers(5, 9))
            if i < N_POS:
                s = np.clip(np.linspace(0, 1, T) + 0.02 * rng.normal(size=T), 0, 1)
                label, kind = "positive", ""
            elif i % 2 == 0:
                s, label, kind = np.linspace(0, 0.5, T), "near_miss", "stops_halfway"
            else:
                up = np.linspace(0, 0.8, T - T // 3)
                s = np.concatenate([up, np.linspace(0.8, 0.1, T // 3)])
                label, kind = "near_miss", "goes_back"
            if skill == "close":
                s = 1.0 - s
            demos.append(
                progress_demo(
                    rng, maps[obj], s, object=obj, skill=skill, mode="keyframe",
                    index=i, label=label, kind=kind,
                )
            )  # fmt: skip
        DemoSet.in_dir(directory, obj, skill, "keyframe").extend(demos)
    return directory


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("transfer_demos"))


@pytest.fixture(scope="module")
def tasks(data_dir):
    return {t.name: t for t in load_tasks(data_dir)}


# --------------------------------------------------------------------------- units


def test_limits_parse_and_nest():
    assert parse_limits("all,10, 5,2") == [None, 10, 5, 2]
    assert parse_limits(["-", 3, "3"]) == [None, 3]
    for bad in ("0", "x", ""):
        with pytest.raises(ValueError):
            parse_limits(bad)
    assert limit_demos(list("abcdef"), 2) == ["a", "b"]
    assert limit_demos(list("abc"), 10) == list("abc")
    assert limit_demos(list("abc"), None) == list("abc")
    assert object_transfer_demos([1, 2], [3]) == [1, 2, 3]
    with pytest.raises(ValueError):
        object_transfer_demos([1], [])


def test_target_split_is_the_monitoring_split_with_nested_limits(tasks):
    task = tasks["box1_close_keyframe"]
    for seed in range(4):
        sp = target_split(task, seed)
        mon = split_indices(N_POS, N_NM, seed, task.name)
        for k in ("train", "val", "test", "near_miss"):
            np.testing.assert_array_equal(sp[k], mon[k])
        # The order is a permutation of the training split; limits take a prefix.
        assert sorted(sp["order"]) == sorted(sp["train"])
        two, three = set(sp["order"][:2]), set(sp["order"][:3])
        assert two < three <= set(sp["train"])
    orders = {tuple(target_split(task, s)["order"]) for s in range(6)}
    assert len(orders) > 1


def test_settings_defaults_are_those_of_the_learning_code():
    # The settings module is cheap to import (the CLI builds its options from it),
    # so it states these values itself; they must stay the learning code's.
    assert TransferSettings().lr_scale == FINE_TUNE_LR_SCALE
    assert sorted(TESTS) == sorted(SIGNIFICANCE_TESTS)
    # One default number of epochs for every experiment: the thesis model's.
    assert MonitoringSettings().epochs == ThesisModelConfig().epochs
    assert TransferSettings().epochs == ThesisModelConfig().epochs


def test_settings_are_the_monitoring_settings_plus_the_transfer_arms():
    st = TransferSettings(epochs=60, eval_every=20, val_hmm_restarts=1, lr_scale=0.3)
    assert isinstance(st, MonitoringSettings)
    assert st.monitoring() == MonitoringSettings(
        epochs=60, eval_every=20, val_hmm_restarts=1
    )
    # The stored form every record carries (and a re-run compares).
    assert TransferSettings().to_dict() == {
        "epochs": 400,
        "eval_every": 50,
        "latent_dim": 8,
        "hmm_restarts": 3,
        "val_hmm_restarts": None,
        # Added with the relative hinge margin (records without it: "literal").
        "contrastive_margin": "relative",
        "only_agreeing": False,
        "lr_scale": 0.2,
        "split": [0.5, 0.25, 0.25],
        "record_version": 1,
    }
    with pytest.raises(ValueError, match="eval_every"):
        TransferSettings(eval_every=0)  # the monitoring checks still apply
    with pytest.raises(ValueError, match="lr_scale"):
        TransferSettings(lr_scale=0.0)


def test_make_pairs(tasks):
    ts = list(tasks.values())
    assert make_pairs(ts, "skill") == [
        ("box1_open_keyframe", "box1_close_keyframe"),
        ("box1_close_keyframe", "box1_open_keyframe"),
    ]
    assert make_pairs(ts, "object") == [
        ("box1_open_keyframe", "box2_open_keyframe"),
        ("box2_open_keyframe", "box1_open_keyframe"),
    ]
    with pytest.raises(ValueError):
        make_pairs(ts, "domain")


def test_compare_accuracies_welch_and_others():
    a = [0.90, 0.95, 1.00, 0.92]
    b = [0.50, 0.60, 0.55, 0.58]
    t = compare_accuracies(a, b)
    assert t.effect == "positive" and t.p_value < 0.001
    # Welch's statistic by hand (ddof = 1 variances).
    va, vb = np.var(a, ddof=1), np.var(b, ddof=1)
    want = (np.mean(a) - np.mean(b)) / math.sqrt(va / 4 + vb / 4)
    assert t.statistic == pytest.approx(want)
    assert t.diff == pytest.approx(np.mean(a) - np.mean(b))
    assert compare_accuracies(b, a).effect == "negative"
    close = compare_accuracies([0.8, 0.9, 0.7], [0.85, 0.75, 0.8])
    assert close.effect == "none" and close.p_value > 0.5
    # No spread: significant exactly when the means differ.
    assert compare_accuracies([1.0, 1.0], [1.0, 1.0]).effect == "none"
    const = compare_accuracies([1.0, 1.0], [0.5, 0.5])
    assert const.effect == "positive" and const.p_value == 0.0
    single = compare_accuracies([1.0], [0.0, 0.1])
    assert single.effect == "none" and single.p_value is None
    assert compare_accuracies(a, b, test="mannwhitney").p_value == pytest.approx(
        0.0286, abs=1e-3
    )  # exact two-sided U test, 4 vs 4 fully separated: 2 / C(8, 4)
    paired = compare_accuracies([0.6, 0.7, 0.8], [0.5, 0.6, 0.71], test="paired")
    assert paired.effect == "positive"
    with pytest.raises(ValueError):
        compare_accuracies([1, 2], [1], test="paired")
    with pytest.raises(ValueError):
        compare_accuracies(a, b, test="ttest")
    assert count_effects([t, close, const, compare_accuracies(b, a)]) == {
        "positive": 2,
        "negative": 1,
        "none": 1,
    }


def test_detectable_difference_is_the_difference_found_at_80_percent_power():
    from scipy import stats

    rng = np.random.default_rng(0)
    a, b = rng.normal(0.8, 0.12, 20), rng.normal(0.75, 0.14, 20)
    sa, sb = np.std(a, ddof=1), np.std(b, ddof=1)
    sd = np.std(a - b, ddof=1)
    welch = detectable_difference(a, b)
    paired = detectable_difference(a, b, test="paired")
    # Simulated experiments with these spreads and a true difference of the
    # detectable size: the tests find it in 80 % of them.
    draws = 20000
    x = rng.normal(welch, sa, (draws, 20))
    y = rng.normal(0.0, sb, (draws, 20))
    found = stats.ttest_ind(x, y, axis=1, equal_var=False).pvalue < 0.05
    assert found.mean() == pytest.approx(0.80, abs=0.015)
    d = rng.normal(paired, sd, (draws, 20))
    assert (stats.ttest_1samp(d, 0.0, axis=1).pvalue < 0.05).mean() == pytest.approx(
        0.80, abs=0.015
    )
    # Many seeds: the normal approximation (z_0.975 + z_0.8) * standard error.
    big_a, big_b = rng.normal(0.8, 0.1, 400), rng.normal(0.8, 0.2, 400)
    se = math.sqrt(np.var(big_a, ddof=1) / 400 + np.var(big_b, ddof=1) / 400)
    assert detectable_difference(big_a, big_b) == pytest.approx(2.8016 * se, rel=0.01)
    # Fewer seeds need larger effects; stricter alpha too.
    assert detectable_difference(a[:5], b[:5]) > welch
    assert detectable_difference(a, b, alpha=0.01) > welch
    # Not defined: one seed on a side, no spread, a rank test.
    assert detectable_difference([0.9], [0.5, 0.6]) is None
    assert detectable_difference([0.9, 0.9], [0.5, 0.5]) is None
    assert detectable_difference(a, b, test="mannwhitney") is None
    with pytest.raises(ValueError, match="power"):
        detectable_difference(a, b, power=0.01)
    with pytest.raises(ValueError, match="paired"):
        detectable_difference(a, b[:5], test="paired")


def test_sign_test_across_pairs():
    assert sign_test([0.1] * 13 + [-0.01]) == {
        "higher": 13,
        "lower": 1,
        "ties": 0,
        "p_value": pytest.approx(30 / 2**14),  # 2 * (1 + 14) / 2^14
    }
    assert sign_test([0.1, -0.1, 0.0]) == {
        "higher": 1,
        "lower": 1,
        "ties": 1,
        "p_value": 1.0,
    }
    assert sign_test([0.0, 0.0])["p_value"] is None


# --------------------------------------------------------------------------- models


def _config(seed: int, **kw) -> ThesisModelConfig:
    return ThesisModelConfig.for_mode("keyframe", epochs=EPOCHS, seed=seed, **kw)


def test_skill_transfer_copies_encoder_and_decoder_and_fine_tunes_at_0_2x(tasks):
    source_demos = tasks["box1_open_keyframe"].positives[:4]
    target_demos = tasks["box1_close_keyframe"].positives[:2]
    source = ThesisModel(_config(1)).fit(source_demos)
    cfg = _config(9)
    new = skill_transfer_model(source, cfg)

    # Before fine-tuning: Encoder and Decoder equal the source's, as copies.
    for name in ("encoder", "decoder"):
        a = getattr(source.network_, name).state_dict()
        b = getattr(new.network_, name).state_dict()
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(a[k], b[k]), k
            assert a[k].data_ptr() != b[k].data_ptr()
    # The NSP is not copied: it is the fresh initialisation of the target's seed.
    fresh = ThesisModel(cfg)._build_network(new.input_dim_, new.action_dim_)
    for k, v in new.network_.nsp.state_dict().items():
        assert torch.equal(v, fresh.nsp.state_dict()[k]), k
        assert not torch.equal(v, source.network_.nsp.state_dict()[k]), k
    x = target_demos[0][0]
    np.testing.assert_array_equal(new.transform(x), source.transform(x))

    # Fine-tuning: one Adam group over every parameter at 0.2 x the rate.
    new.fit(target_demos)
    groups = new.optimizer_.param_groups
    assert len(groups) == 1
    assert groups[0]["lr"] == pytest.approx(0.2 * cfg.lr)
    assert groups[0]["lr"] == pytest.approx(2e-4)
    n_params = sum(p.numel() for p in new.network_.parameters())
    assert sum(p.numel() for p in groups[0]["params"]) == n_params
    # All modules were trained, starting from the copies; standardization kept.
    enc_src = source.network_.encoder.state_dict()
    assert any(
        not torch.equal(v, enc_src[k])
        for k, v in new.network_.encoder.state_dict().items()
    )
    np.testing.assert_array_equal(new.x_mean_, source.x_mean_)
    # From scratch: the full rate.
    scratch = ThesisModel(cfg).fit(target_demos)
    assert scratch.optimizer_.param_groups[0]["lr"] == pytest.approx(1e-3)
    with pytest.raises(ValueError, match="lr_scale"):
        skill_transfer_model(source, cfg, lr_scale=0.0)
    with pytest.raises(TypeError):
        skill_transfer_model(object(), cfg)


def test_freeze_epochs_holds_the_copied_modules_then_fine_tunes(tasks):
    source_demos = tasks["box1_open_keyframe"].positives[:4]
    target_demos = tasks["box1_close_keyframe"].positives[:2]
    source = ThesisModel(_config(1)).fit(source_demos)
    src_state = {
        name: {
            k: v.clone() for k, v in getattr(source.network_, name).state_dict().items()
        }
        for name in ("encoder", "decoder")
    }

    def changed(model: ThesisModel, name: str) -> bool:
        state = getattr(model.network_, name).state_dict()
        return any(not torch.equal(v, src_state[name][k]) for k, v in state.items())

    # Frozen for every epoch: the copied modules stay the source's, the NSP learns,
    # and the latents are the source model's.
    frozen = skill_transfer_model(source, _config(9), freeze_epochs=EPOCHS)
    nsp0 = {k: v.clone() for k, v in frozen.network_.nsp.state_dict().items()}
    frozen.fit(target_demos)
    assert not changed(frozen, "encoder") and not changed(frozen, "decoder")
    assert any(
        not torch.equal(v, nsp0[k]) for k, v in frozen.network_.nsp.state_dict().items()
    )
    x = target_demos[0][0]
    np.testing.assert_array_equal(frozen.transform(x), source.transform(x))
    assert all(p.requires_grad for p in frozen.network_.parameters())
    # Frozen for half the epochs: then fine-tuned, but not as the unfrozen copy is.
    half = skill_transfer_model(source, _config(9), freeze_epochs=EPOCHS // 2).fit(
        target_demos
    )
    full = skill_transfer_model(source, _config(9)).fit(target_demos)
    assert changed(half, "encoder") and changed(full, "encoder")
    assert not np.allclose(half.transform(x), full.transform(x))
    assert full.history_ != half.history_
    # The frozen epochs train the NSP exactly as a fully frozen run's first epochs.
    np.testing.assert_allclose(
        half.history_[: EPOCHS // 2], frozen.history_[: EPOCHS // 2], rtol=1e-6
    )

    # A fit that stops early leaves no module frozen.
    def stop(model: ThesisModel) -> float:
        raise RuntimeError("stop")

    stopped = skill_transfer_model(source, _config(9), freeze_epochs=EPOCHS)
    with pytest.raises(RuntimeError, match="stop"):
        stopped.fit(target_demos, select_fn=stop)
    assert all(p.requires_grad for p in stopped.network_.parameters())
    with pytest.raises(ValueError, match="freeze_epochs"):
        skill_transfer_model(source, _config(9), freeze_epochs=-1)
    with pytest.raises(ValueError, match="freeze_epochs"):
        TransferSettings(freeze_epochs=1.5)


def test_the_copy_before_fine_tuning_is_a_selection_candidate(tasks):
    source_demos = tasks["box1_open_keyframe"].positives[:4]
    target_demos = tasks["box1_close_keyframe"].positives[:2]
    source = ThesisModel(_config(1)).fit(source_demos)
    x = target_demos[0][0]
    z_copy = source.transform(x)
    calls = []

    def copy_best(model: ThesisModel) -> float:
        # 1 for the untouched copy, 0 once fine-tuning moved its latents.
        calls.append(model)
        return float(np.array_equal(model.transform(x), z_copy))

    kept = skill_transfer_model(source, _config(9)).fit(
        target_demos, select_fn=copy_best
    )
    assert [e for e, _ in kept.select_history_] == [-1, EVAL_EVERY - 1, EPOCHS - 1]
    assert [s for _, s in kept.select_history_] == [1.0, 0.0, 0.0]
    assert kept.best_epoch_ == -1
    np.testing.assert_array_equal(kept.transform(x), z_copy)
    # A fine-tuned epoch scoring as well wins the tie (the later epoch).
    tuned = skill_transfer_model(source, _config(9)).fit(
        target_demos, select_fn=lambda m: 0.5
    )
    assert tuned.best_epoch_ == EPOCHS - 1
    assert not np.array_equal(tuned.transform(x), z_copy)
    # Off: only the fine-tuned epochs compete; from scratch there is no copy.
    off = skill_transfer_model(source, _config(9), select_copy=False).fit(
        target_demos, select_fn=copy_best
    )
    assert [e for e, _ in off.select_history_] == [EVAL_EVERY - 1, EPOCHS - 1]
    assert off.best_epoch_ == EPOCHS - 1
    scratch = ThesisModel(_config(9)).fit(target_demos, select_fn=lambda m: 0.5)
    assert scratch.select_history_[0][0] == EVAL_EVERY - 1


def test_jobs_skill_fine_tunes_and_object_trains_on_the_union(tasks):
    settings = TransferSettings(**SETTINGS)
    tgt, src = tasks["box2_open_keyframe"], tasks["box1_open_keyframe"]
    obj = run_transfer_job(
        TransferJob("object", tgt.name, 0, src.name, (None, 2)), tgt, src, settings
    )
    assert [r["error"] for r in obj] == [None, None]
    split = target_split(tgt, 0)
    for r, n_tgt in zip(obj, (4, 2), strict=True):
        # Every source positive (the source's demos are never the target's).
        assert r["source_train_ids"] == src.positive_ids
        assert r["object_settings"] == {"hmm": "target", "source_train": "all"}
        assert r["n_source_train"] == N_POS and r["n_target_train"] == n_tgt
        assert r["n_train"] == N_POS + n_tgt  # the union
        assert r["lr"] == pytest.approx(1e-3)
        assert r["test_ids"] == [tgt.positive_ids[i] for i in split["test"]]
    assert set(obj[1]["target_train_ids"]) < set(obj[0]["target_train_ids"])

    tgt = tasks["box1_close_keyframe"]
    skill = run_transfer_job(
        TransferJob("skill", tgt.name, 0, src.name, (2,)), tgt, src, settings
    )
    assert skill[0]["error"] is None
    assert skill[0]["lr"] == pytest.approx(0.2e-3)
    assert skill[0]["n_train"] == skill[0]["n_target_train"] == 2
    # The source trains on all its positives but the validation ones it selects on.
    src_val = split_indices(N_POS, N_NM, 0, src.name)["val"]
    assert src_val.size > 0
    assert skill[0]["n_source_train"] == N_POS - src_val.size
    assert set(skill[0]["source_train_ids"]) == {
        src.positive_ids[i] for i in range(N_POS) if i not in src_val
    }
    # The copy before fine-tuning was a selection candidate (epoch -1).
    assert skill[0]["select_history"][0][0] == -1
    assert [e for e, _ in skill[0]["select_history"][1:]] == [
        EVAL_EVERY - 1,
        EPOCHS - 1,
    ]
    # The old protocol: the source split's training half, no copy candidate.
    old = dc.replace(settings, source_train="split", select_copy=False)
    skill_old = run_transfer_job(
        TransferJob("skill", tgt.name, 0, src.name, (2,)), tgt, src, old
    )[0]
    src_train = split_indices(N_POS, N_NM, 0, src.name)["train"]
    assert skill_old["source_train_ids"] == [src.positive_ids[i] for i in src_train]
    assert skill_old["n_source_train"] == 4
    assert [e for e, _ in skill_old["select_history"]] == [EVAL_EVERY - 1, EPOCHS - 1]
    for r in (*obj, *skill):
        assert 0.0 <= r["accuracy"] <= r["optimal_accuracy"] <= 1.0


# --------------------------------------------------------------------------- runner


@pytest.fixture(scope="module")
def run(data_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("transfer") / "out"
    summaries = _transfer(
        data_dir, "skill,object", "all,2", seeds=2, out=out, **SETTINGS
    )
    return out, summaries


def test_experiment_writes_results_tables_and_figures(run, tasks):
    out, summaries = run
    assert set(summaries) == {"skill", "object"}
    lines = [json.loads(s) for s in (out / RESULTS_FILE).read_text().splitlines()]
    # scratch: 3 targets, skill and object: 2 pairs each; x 2 limits x 2 seeds.
    assert len(lines) == (3 + 2 + 2) * 2 * 2
    assert all(r["error"] is None for r in lines)
    for s, fig in (("skill", "fig8_2_skill.png"), ("object", "fig8_3_object.png")):
        summ = json.loads((out / f"summary_{s}.json").read_text())
        assert summ["test"] == "welch" and summ["alpha"] == 0.05
        assert summ["limits"] == ["all", "2"]
        assert len(summ["pairs"]) == 2
        for lim in ("all", "2"):
            assert sum(summ["counts"]["all"][lim].values()) == 2
            for p in summ["pairs"]:
                cell = p["limits"][lim]
                assert cell["with"]["n"] == cell["without"]["n"] == 2
                assert cell["n_target_train"] == (4 if lim == "all" else 2)
                assert cell["test"]["effect"] in ("positive", "negative", "none")
                recs = {
                    arm: [
                        r
                        for r in lines
                        if r["task"] == p["target"]
                        and r["method"] == method
                        and r["limit"] == (None if lim == "all" else 2)
                    ]
                    for arm, method in (
                        ("with", f"{s}:{p['source']}"),
                        ("without", "scratch"),
                    )
                }
                assert cell["detectable"] == detectable_difference(
                    *([r["accuracy"] for r in recs[arm]] for arm in ("with", "without"))
                )
                for arm, rs in recs.items():
                    assert len(rs) == 2
                    assert cell[f"optimal_{arm}"]["mean"] == pytest.approx(
                        np.mean([r["optimal_accuracy"] for r in rs])
                    )
                    for f, v in cell["verdicts"].items():
                        assert v[arm] == pytest.approx(np.mean([r[f] for r in rs]))
                    for r in rs:  # the reasons agree with the verdicts
                        rejected = 1 - r["positive_accuracy"]
                        why = (
                            r["positive_not_terminal"],
                            r["positive_below_threshold"],
                        )
                        assert max(why) - 1e-9 <= rejected <= sum(why) + 1e-9
                assert cell["optimal_test"]["effect"] in (
                    "positive",
                    "negative",
                    "none",
                )
            assert sum(summ["optimal_counts"]["all"][lim].values()) == 2
            diffs = [p["limits"][lim]["test"]["diff"] for p in summ["pairs"]]
            across = summ["across_pairs"][lim]
            assert across == {
                **sign_test(diffs),
                "mean_difference": pytest.approx(np.mean(diffs)),
            }
            assert across["higher"] + across["lower"] + across["ties"] == 2
        table = (out / f"table_{s}.txt").read_text()
        assert "optimal threshold (all modes)" in table and "opt with" in table
        assert "sign test p" in table and "detect" in table
        assert "Welch" in table and "Positive transfer" in table
        assert "box1_open -> " in table
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # Without transfer at limit "all" is the monitoring experiment's "ours".
    task = tasks["box1_close_keyframe"]
    mon = run_job(
        JobSpec(task.name, "ours", 1),
        task,
        MonitoringSettings(epochs=EPOCHS, eval_every=EVAL_EVERY, hmm_restarts=1),
    )
    mine = next(
        r
        for r in lines
        if r["task"] == task.name
        and r["method"] == "scratch"
        and r["seed"] == 1
        and r["limit"] is None
    )
    assert mine["accuracy"] == mon["accuracy"]
    assert mine["best_epoch"] == mon["best_epoch"]


def _write_rgb_sidecars(data_dir: Path) -> None:
    """A second feature domain of the same frames: 48-D features, a nonlinear and
    noisier function of the same progress (as stored in the PCAE features)."""
    from lfd_drake.data.features import features_path, source_crc, write_sidecar
    from lfd_drake.data.load import load_dataset

    w = np.random.default_rng(11).normal(size=(128, 48)) / np.sqrt(128)
    by_set: dict[tuple, dict[int, dict]] = {}
    for d in load_dataset(data_dir, clouds=False):
        rng = np.random.default_rng(d.demo_index)
        x = np.tanh(np.asarray(d.features, np.float64) @ w)
        x += 0.2 * rng.normal(size=x.shape)
        by_set.setdefault(d.set_key, {})[d.demo_index] = {
            "n_frames": len(d.time),
            "source_crc": source_crc(d.time, d.q),
            "observed": np.ones(len(d.time), bool),
            "features_rgb": x.astype(np.float32),
        }
    for key, demos in by_set.items():
        path = features_path(data_dir, key)
        path.parent.mkdir(exist_ok=True)
        write_sidecar(path, key, "_".join(key) + ".h5", demos)


def test_domain_adaptation_runs_and_beats_untrained_encoder(tmp_path):
    data = make_dataset(tmp_path / "data")
    _write_rgb_sidecars(data)
    out = tmp_path / "out"
    summ = _transfer(
        data, "domain", "all,2", seeds=1, out=out, sets="box1_open_keyframe",
        **SETTINGS,
    )["domain"]  # fmt: skip
    assert summ["features"] == "rgb"
    assert [(p["source"], p["target"]) for p in summ["pairs"]] == [
        ("box1_open_keyframe", "box1_open_keyframe")
    ]
    lines = [json.loads(s) for s in (out / RESULTS_FILE).read_text().splitlines()]
    assert {r["method"] for r in lines} == {"scratch:rgb", "domain:box1_open_keyframe"}
    assert len(lines) == 2 * 2 and all(r["error"] is None for r in lines)
    for r in lines:
        assert r["features"] == "rgb"
        if r["arm"] == "domain":
            # The adapted encoder reproduces the source latents of held-out test
            # frames better than the same encoder untrained.
            assert r["test_latent_mse"] < 0.5 * r["test_latent_mse_untrained"]
            assert r["n_source_train"] == 4
            assert r["n_target_train"] == (2 if r["limit"] == 2 else 4)
    table = (out / "table_domain.txt").read_text()
    assert "box1_open: pcae -> rgb" in table
    assert (out / "fig8_5_domain.png").read_bytes()[:4] == b"\x89PNG"


def test_domain_hmm_source_reuses_and_refit_refits_on_adapted_latents(tmp_path):
    from lfd_drake.experiments.common import derived_seed
    from lfd_drake.learning.domain import DomainAdaptedEncoder
    from lfd_drake.learning.goal_model import GoalHMM

    data = make_dataset(tmp_path / "data")
    _write_rgb_sidecars(data)
    name = "box1_open_keyframe"
    src = load_tasks(data, [name])[0]
    tgt = load_tasks(data, [name], features="rgb")[0]
    seed, limits = 0, (None, 2)
    recs = {}
    for variant in ("source", "refit"):
        st = TransferSettings(**SETTINGS, domain_hmm=variant)
        job = TransferJob("domain", name, seed, name, limits, "rgb")
        recs[variant] = {r["limit"]: r for r in run_transfer_job(job, tgt, src, st)}
        assert all(r["error"] is None for r in recs[variant].values())
        assert all(
            r["domain_settings"] == {"hmm": variant, "version": 2}
            for r in recs[variant].values()
        )
    st = TransferSettings(**SETTINGS)
    source_model, source_hmm, _ = pretrain_source(
        src, seed, st.monitoring(), keep_hmm=True
    )
    split = target_split(tgt, seed)
    val = ([tgt.positives[i] for i in split["val"]],) + (
        [src.positives[i] for i in split["val"]],
    )
    for limit in limits:
        s, r = recs["source"][limit], recs["refit"][limit]
        # Same split, same adapted encoder, hence the same latent errors.
        assert s["test_latent_mse"] == r["test_latent_mse"]
        assert s["source_accuracy"] == r["source_accuracy"]
        # source: the source goal HMM, its threshold from the source latents.
        assert s["threshold"] == source_hmm.threshold_
        assert s["n_states"] == source_hmm.n_states_
        # refit: a goal HMM fitted on the adapted latents of the limited target
        # training demos, with the other arms' HMM seed.
        idx = limited_indices(split, limit)
        adapted = DomainAdaptedEncoder(
            source_model, epochs=EPOCHS, seed=derived_seed(seed, name, 2)
        ).fit(
            [tgt.positives[i] for i in idx],
            [src.positives[i] for i in idx],
            validation=val,
        )
        assert adapted.latent_mse(
            [tgt.positives[i] for i in split["test"]],
            [src.positives[i] for i in split["test"]],
        ) == pytest.approx(r["test_latent_mse"])
        hmm = GoalHMM(n_init=1, seed=r["hmm_seed"], n_threads=1).fit(
            adapted.transform_demos([tgt.positives[i] for i in idx])
        )
        assert r["threshold"] == pytest.approx(hmm.threshold_)
        assert r["n_states"] == hmm.n_states_
        assert r["threshold"] != s["threshold"]
    # A run of the other variant refuses the stored domain records.
    out = tmp_path / "out"
    _transfer(data, "domain", "2", seeds=1, out=out, sets=name, **SETTINGS)
    with pytest.raises(ValueError, match="other settings"):
        _transfer(
            data, "domain", "2", seeds=1, out=out, sets=name, domain_hmm="refit",
            **SETTINGS,
        )  # fmt: skip
    with pytest.raises(ValueError, match="domain_hmm"):
        TransferSettings(domain_hmm="target")


def test_object_hmm_target_refits_the_goal_hmm_on_the_target_demos(
    tasks, data_dir, tmp_path
):
    src, tgt = tasks["box1_open_keyframe"], tasks["box2_open_keyframe"]
    job = TransferJob("object", tgt.name, 0, src.name, (2,))
    recs = {}
    for variant in ("combined", "target"):
        st = TransferSettings(**SETTINGS, object_hmm=variant)
        (recs[variant],) = run_transfer_job(job, tgt, src, st)
        assert recs[variant]["error"] is None
        assert recs[variant]["object_settings"] == {
            "hmm": variant,
            "source_train": "all",
        }
    c, t = recs["combined"], recs["target"]
    # The same representation (the same union, seeds and epochs) ...
    assert c["best_epoch"] == t["best_epoch"]
    assert c["select_history"] == t["select_history"]
    # ... and, for "target", a goal HMM on the 2 target demos' latents only.
    assert t["threshold"] != c["threshold"]
    split = target_split(tgt, 0)
    idx = limited_indices(split, 2)
    assert len(idx) == 2 and t["n_target_train"] == 2 and t["n_train"] > 2
    st = TransferSettings(**SETTINGS, object_hmm="target")
    assert st.to_dict() == TransferSettings(**SETTINGS).to_dict()
    assert TransferSettings().object_hmm == "target"  # the default
    # A run of the other variant refuses the stored object records, naming the
    # option that reads them; old records without object_settings count as
    # "combined" on the source split's training half.
    out = tmp_path / "out"
    sets = f"{src.name},{tgt.name}"
    _transfer(
        data_dir, "object", "2", seeds=1, out=out, sets=sets,
        object_hmm="combined", **SETTINGS,
    )  # fmt: skip
    with pytest.raises(ValueError, match="other settings.*--object-hmm combined"):
        _transfer(data_dir, "object", "2", seeds=1, out=out, sets=sets, **SETTINGS)
    lines = (out / RESULTS_FILE).read_text().splitlines()
    old = []
    for line in lines:
        rec = json.loads(line)
        rec.pop("object_settings", None)
        old.append(json.dumps(rec))
    (out / RESULTS_FILE).write_text("\n".join(old) + "\n")
    again = _transfer(
        data_dir, "object", "2", seeds=1, out=out, sets=sets,
        object_hmm="combined", source_train="split", **SETTINGS,
    )  # fmt: skip
    assert again["object"]["run"]["computed"] == 0
    with pytest.raises(ValueError, match="object_hmm"):
        TransferSettings(object_hmm="source")


def test_skill_records_store_freeze_epochs_and_refuse_another(data_dir, tmp_path):
    out = tmp_path / "out"
    sets = "box1_open_keyframe,box1_close_keyframe"
    kw = dict(seeds=1, out=out, sets=sets, plots=False, **SETTINGS)
    first = _transfer(data_dir, "skill", "2", freeze_epochs=EPOCHS, **kw)
    arm = {"source_train": "all", "select_copy": True}
    assert first["skill"]["skill_settings"] == {"freeze_epochs": EPOCHS, **arm}
    recs = [json.loads(line) for line in (out / RESULTS_FILE).read_text().splitlines()]
    skill = [r for r in recs if r["arm"] == "skill"]
    assert len(skill) == 2 and all(r["error"] is None for r in skill)
    assert all(r["skill_settings"] == {"freeze_epochs": EPOCHS, **arm} for r in skill)
    assert all("skill_settings" not in r for r in recs if r["arm"] == "scratch")
    # The thesis's procedure (the default) does not read them, and says which does.
    with pytest.raises(ValueError, match=f"other settings.*--freeze-epochs {EPOCHS}"):
        _transfer(data_dir, "skill", "2", **kw)
    # Records written before skill_settings existed froze nothing, trained the
    # source on the split's training half and did not select the copy.
    old = []
    for r in recs:
        r.pop("skill_settings", None)
        old.append(json.dumps(r))
    (out / RESULTS_FILE).write_text("\n".join(old) + "\n")
    legacy = {"source_train": "split", "select_copy": False}
    with pytest.raises(ValueError, match="other settings"):
        _transfer(data_dir, "skill", "2", **kw)
    again = _transfer(data_dir, "skill", "2", **legacy, **kw)
    assert again["skill"]["run"]["computed"] == 0
    assert again["skill"]["skill_settings"] == {"freeze_epochs": 0, **legacy}
    # The CLI option reaches the arm: it now refuses the thesis-procedure records.
    args = build_parser().parse_args(
        [
            "experiment", "transfer", "--setting", "skill", "--data", str(data_dir),
            "--out", str(out), "--sets", sets, "--limits", "2", "--seeds", "1",
            "--epochs", str(EPOCHS), "--eval-every", str(EVAL_EVERY),
            "--hmm-restarts", "1", "--freeze-epochs", "5", "--json",
        ]
    )  # fmt: skip
    with pytest.raises(ValueError, match="--freeze-epochs 0 reads them"):
        run_handler(args)
    # Records of other data name the fingerprints, not the (equal) settings.
    lines = (out / RESULTS_FILE).read_text().splitlines()
    rec = json.loads(lines[0])
    rec["data_fingerprint"] = "f" * 16
    (out / RESULTS_FILE).write_text("\n".join([json.dumps(rec), *lines[1:]]) + "\n")
    with pytest.raises(ValueError, match="other data .stored {'data': 'ffff") as err:
        _transfer(data_dir, "skill", "2", **kw)
    assert "still being recorded" in str(err.value)
    assert "'epochs'" not in str(err.value)


def test_experiment_resumes_and_cli(run, data_dir, capsys):
    out, _ = run
    n_lines = len((out / RESULTS_FILE).read_text().splitlines())
    again = _transfer(data_dir, "object", "all,2", seeds=2, out=out, **SETTINGS)
    assert again["object"]["run"]["computed"] == 0
    assert again["object"]["run"]["skipped"] == (2 + 2) * 2 * 2
    assert len((out / RESULTS_FILE).read_text().splitlines()) == n_lines
    # Summarising only runs nothing, even for records that are missing.
    partial = _transfer(
        data_dir, "object", "all,2", seeds=3, out=out, summary_only=True, **SETTINGS
    )["object"]
    assert partial["run"]["computed"] == 0 and partial["run"]["summary_only"]
    assert partial["counts"]["all"]["2"]["untested"] == 0
    assert partial["pairs"][0]["limits"]["2"]["with"]["n"] == 2
    assert len((out / RESULTS_FILE).read_text().splitlines()) == n_lines
    with pytest.raises(ValueError, match="other settings"):
        _transfer(data_dir, "object", "2", seeds=1, out=out, epochs=EPOCHS + 1)

    args = build_parser().parse_args(
        [
            "experiment", "transfer", "--setting", "skill", "--data", str(data_dir),
            "--out", str(out), "--limits", "all,2", "--seeds", "2", "--epochs",
            str(EPOCHS), "--eval-every", str(EVAL_EVERY), "--hmm-restarts", "1",
            "--json",
        ]
    )  # fmt: skip
    assert run_handler(args) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["skill"]["run"]["computed"] == 0
    assert (
        printed["skill"]["counts"]["all"]["2"]
        == json.loads((out / "summary_skill.json").read_text())["counts"]["all"]["2"]
    )

    # The domain setting needs target-domain features: none here.
    with pytest.raises(ValueError, match="no sets with rgb features"):
        _transfer(data_dir, "domain", "2", seeds=1, out=out, **SETTINGS)
