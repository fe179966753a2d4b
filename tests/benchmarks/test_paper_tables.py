"""``benchmarks/paper_tables.py``'s bookkeeping, with its training stages replaced by fakes.

The fakes return a row whose metrics depend on the variant and the seed, so the tables, the
paired comparisons and the choice of what ``--tables`` trains are checked with real numbers in
well under a second (the smoke test in test_benchmark_smoke.py runs the real stages).
"""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def pt():
    spec = importlib.util.spec_from_file_location("paper_tables", ROOT / "benchmarks" / "paper_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# moving-object mATE by variant; `gt` gains 0.01 per seed, so its paired differences vary by seed.
MOVING = {"static": 0.80, "pred": 0.75, "gt": 0.70, "single_frame": 0.78, "local_volume": 0.9, "dort": 0.85}


def _moving(variant: str, seed: int) -> float:
    return MOVING[variant] + (0.01 * seed if variant == "gt" else 0.0)


def _row(moving: float) -> dict:
    return dict(mAP=0.3, mATE=0.5, mAVE=1.0, NDS=0.3, AMOTA=0.1, AMOTP=1.5, recall=0.4, mATE_moving=moving)


@pytest.fixture
def fake_stages(pt, monkeypatch, tmp_path):
    trained = {"detectors": [], "variants": [], "extra_roots": set(), "datasets": [], "frames": set(),
               "stages": [], "evaluations": []}

    def train_detector(stages, name, root, work, iters, extra_roots=()):
        trained["detectors"].append(name)
        trained["detector_extra_roots"] = tuple(extra_roots)
        return f"{name}_cfg", f"{name}.pth", dict(_row(1.0), usable=True)

    def dort_variant_config(det_cfg, det_ckpt, detector, variant, seed, work, iters, extra_roots=(), num_frames=None,
                            shared=False):
        trained["extra_roots"].add(tuple(extra_roots))
        trained["frames"].add(num_frames)
        return (detector, variant, seed)

    def train_and_evaluate(stages, cfg, detector, variant, seed, iters):
        trained["stages"].append(f"{detector}_{variant}_seed{seed}")
        variant = next(v for v in MOVING if variant.startswith(v))   # less the protocol's suffix
        trained["variants"].append((detector, variant, seed))
        return _row(_moving(variant, seed)), f"{detector}_{variant}_{seed}.pth"

    def evaluate_with(stages, cfg, ckpt, stage, out_name, overrides, spec):
        trained["evaluations"].append((stage, overrides))
        if "val_dataloader.dataset.root" in overrides:   # another val split: the run's own row, shifted
            _, variant, seed = cfg
            return _row(_moving(variant, seed) + 0.1)
        return _row(0.6)

    for name, fn in dict(train_detector=train_detector, dort_variant_config=dort_variant_config,
                         train_and_evaluate=train_and_evaluate, evaluate_with=evaluate_with).items():
        monkeypatch.setattr(pt, name, fn)
    monkeypatch.setattr(pt.demo, "ensure_dataset", lambda root, **kw: trained["datasets"].append((root, kw)) or root)
    monkeypatch.setattr(pt, "write", lambda result, out, start: None)
    return trained


def _run(pt, tmp_path, *options, extra_scenes=0, frames=None, detectors=None, ablations=(), detector_extra=False,
         extra_val=False):
    args = pt.argparse.Namespace(seeds=[0, 1, 2], detector_iters=10, dort_iters=5, fig5_iters=[0, 1],
                                 ablations=list(ablations), machine="test", tables=list(options) or list(pt.TABLES),
                                 detectors=detectors or list(pt.DETECTORS), dort_extra_scenes=extra_scenes,
                                 dort_frames=frames, detector_extra_scenes=detector_extra, extra_val=extra_val)
    return pt.run(args, tmp_path / "data", tmp_path / "work", tmp_path / "out", {})


def test_table5_alone_trains_only_the_bevdepth_detector_and_its_motion_variants(pt, fake_stages, tmp_path):
    result = _run(pt, tmp_path, "table5")
    assert fake_stages["detectors"] == ["bevdepth"]
    assert {v for _, v, _ in fake_stages["variants"]} == {"static", "pred", "gt", "single_frame"}
    assert len(fake_stages["variants"]) == 12                       # 4 variants x 3 seeds
    assert set(result) == {"table5", "comparisons", "meta"}
    assert result["table5"]["gt"]["mATE_moving"] == pytest.approx([0.70, 0.71, 0.72])
    assert {c["table"] for c in result["comparisons"]} == {"table5"}
    gt_vs_pred = next(c for c in result["comparisons"]
                      if (c["a"], c["b"], c["metric"]) == ("gt", "pred", "mATE_moving"))
    # differences -0.05, -0.04, -0.03: mean -0.04, SE 0.01 / sqrt(3)
    assert gt_vs_pred["mean"] == pytest.approx(-0.04) and gt_vs_pred["se"] == pytest.approx(0.01 / 3 ** 0.5)
    text = pt.markdown(result)
    assert "Table 5 analog" in text and "Table 4 analog" not in text and "Fig. 5 analog" not in text
    assert "| table5: gt vs pred (lower is better) | mATE_moving | -0.0400 ± 0.0058 | yes |" in text


def test_every_table_by_default(pt, fake_stages, tmp_path):
    result = _run(pt, tmp_path)
    assert fake_stages["detectors"] == ["bevdepth", "pgd"]
    assert len(fake_stages["variants"]) == 18                       # 6 variants x 3 seeds
    assert {"table5", "table4", "fig5", "test_time"} <= set(result)
    assert result["table4"]["pgd"]["dort"]["mATE_moving"] == pytest.approx([0.85, 0.85, 0.85])
    assert result["table4"]["bevdepth"]["proposal"]["mATE_moving"] == [1.0]
    assert {c["table"].split(".")[0] for c in result["comparisons"]} == {"table5", "table4", "test_time"}
    text = pt.markdown(result)
    assert all(s in text for s in ("Table 4 analog", "Fig. 5 analog", "Motion at test time"))
    # Lever 8: each motion's trained runs evaluated with the box-only Kalman update, and compared on NDS.
    assert {t for t, tests in result["test_time"].items() if "kalman_box" in tests} == {"pred", "static", "gt"}
    kalman = [o for stage, o in fake_stages["evaluations"] if stage.endswith("_test_kalman_box")]
    assert len(kalman) == 9 and all(o["model.refine_head.update"] == "kalman" for o in kalman)
    assert {(c["table"], c["metric"]) for c in result["comparisons"] if c["a"] == "kalman_box"} == {
        ("test_time.pred", "NDS"), ("test_time.static", "NDS"), ("test_time.gt", "NDS")}


def test_pgd_alone_trains_only_its_detector_and_table4_rows(pt, fake_stages, tmp_path):
    """``--detectors pgd``: Table 4's PGD rows under any protocol, without the BEVDepth detector,
    Table 5, Fig. 5, the test-time probe or the ablations (which all build on BEVDepth)."""
    result = _run(pt, tmp_path, extra_scenes=5, detectors=["pgd"], ablations=["exact_cells"])
    assert fake_stages["detectors"] == ["pgd"]
    assert sorted({v for _, v, _ in fake_stages["variants"]}) == ["dort", "local_volume"]
    assert len(fake_stages["variants"]) == 6                        # 2 variants x 3 seeds
    assert "pgd_dort_extra_scenes_5_seed2" in fake_stages["stages"]
    assert set(result) == {"table4", "comparisons", "meta"} and set(result["table4"]) == {"pgd"}
    assert result["meta"]["detectors"] == ["pgd"]
    # only the comparisons of the PGD table, the others were not measured
    assert {(c["table"], c["a"], c["b"]) for c in result["comparisons"]} == {
        ("table4.pgd", "dort", "proposal"), ("table4.pgd", "local_volume", "proposal"),
        ("table4.pgd", "dort", "local_volume")}
    text = pt.markdown(result)
    assert "Table 4 analog" in text and "Table 5 analog" not in text and "| bevdepth" not in text
    assert "| pgd dort | 0.3000 ± 0.0000 |" in text


def test_pgd_alone_without_table4_is_refused(pt, capsys):
    with pytest.raises(SystemExit):
        pt.main(["--detectors", "pgd", "--tables", "table5"])
    assert "add table4 to --tables" in capsys.readouterr().err


def test_extra_scenes_are_generated_with_another_seed_and_given_to_every_dort_variant(pt, fake_stages, tmp_path):
    result = _run(pt, tmp_path, "table5", extra_scenes=5)
    extra = tmp_path / "work" / "extra_scenes_5"
    assert fake_stages["datasets"] == [(tmp_path / "data", {}), (extra, dict(scenes=5, seed=pt.EXTRA_SCENES_SEED))]
    assert pt.EXTRA_SCENES_SEED != 0  # the main set's seed: the same scenes again
    assert fake_stages["extra_roots"] == {(extra,)}
    assert result["meta"]["dort_extra_scenes"] == 5
    assert "plus the training split of a 5-scene set they never saw" in pt.markdown(result)


def test_no_extra_scenes_by_request(pt, fake_stages, tmp_path):
    result = _run(pt, tmp_path, "table5", extra_scenes=0)
    assert fake_stages["extra_roots"] == {()} and len(fake_stages["datasets"]) == 1
    assert "never saw" not in pt.markdown(result)
    assert fake_stages["frames"] == {None} and "past ones" not in pt.markdown(result)


def test_dort_frames_reach_every_dort_variant_and_the_caption(pt, fake_stages, tmp_path):
    result = _run(pt, tmp_path, "table5", "table4", frames=3)
    assert fake_stages["frames"] == {3} and result["meta"]["dort_frames"] == 3
    assert "refining from 3 frames (the current keyframe and 2 past ones)" in pt.markdown(result)


def test_another_protocol_names_its_runs_apart(pt, fake_stages, tmp_path):
    """The paper's protocol keeps the names it always had; extra scenes or frames get their own, so a
    second protocol in the same work dir leaves the first one's checkpoints and stages alone."""
    _run(pt, tmp_path, "table5")
    assert "bevdepth_pred_seed0" in fake_stages["stages"]
    fake_stages["stages"].clear()
    _run(pt, tmp_path, "table5", extra_scenes=5, frames=3)
    assert "bevdepth_pred_extra_scenes_5_frames3_seed0" in fake_stages["stages"]
    assert not any(name.endswith(("pred_seed0", "static_seed1")) for name in fake_stages["stages"])
    assert pt.protocol_suffix() == "" and pt.protocol_suffix([tmp_path / "extra_scenes_30"]) == "_extra_scenes_30"


def test_the_work_dir_names_the_protocol(pt, tmp_path):
    from dort_plugin import demo

    det_cfg = demo.detector_config(tmp_path / "data", tmp_path / "detector", iters=1)
    ckpt = tmp_path / "detector" / "latest.pth"
    paper = pt.dort_variant_config(det_cfg, ckpt, "bevdepth", "pred", 1, tmp_path, 5)
    longer = pt.dort_variant_config(det_cfg, ckpt, "bevdepth", "pred", 1, tmp_path, 5, (), 3)
    assert Path(paper.work_dir) == tmp_path / "bevdepth" / "pred_seed1"
    assert Path(longer.work_dir) == tmp_path / "bevdepth" / "pred_frames3_seed1"
    ablation = pt.ablation_config(det_cfg, ckpt, "exact_cells", 0, tmp_path, 5, (), 3)
    assert Path(ablation.work_dir).name == "ablation_exact_cells_frames3_seed0"


def test_dort_frames_set_the_model_the_datasets_and_their_own_cache(pt, tmp_path):
    """The real config builder: 3 frames around the 2-frame detector, the 1-frame control still 1."""
    from dort_plugin import demo

    root = tmp_path / "data"
    det_cfg = demo.detector_config(root, tmp_path / "detector", iters=1)
    ckpt = tmp_path / "detector" / "latest.pth"
    pred = pt.dort_variant_config(det_cfg, ckpt, "bevdepth", "pred", 0, tmp_path, 5, (), 3)
    single = pt.dort_variant_config(det_cfg, ckpt, "bevdepth", "single_frame", 0, tmp_path, 5, (), 3)
    assert pred.model.num_frames == 3 and single.model.num_frames == 1
    assert pred.train_dataloader.dataset.num_frames == pred.val_dataloader.dataset.num_frames == 3
    assert pred.model.cache_dir == str(demo.detector_cache_dir(ckpt, 3)) != str(demo.detector_cache_dir(ckpt))
    assert pt.digest(pred) != pt.digest(pt.dort_variant_config(det_cfg, ckpt, "bevdepth", "pred", 0, tmp_path, 5))


def test_a_stage_trained_on_other_scenes_is_stale(pt):
    from registry import Config

    part = dict(type="NuScenesDataset", root="data/synthetic", split="train", pipeline=[])
    base = dict(model=dict(type="DORT"), train_cfg=dict(max_iters=5))
    own = Config(dict(base, train_dataloader=dict(dataset=part)))
    images_dropped = Config(dict(base, train_dataloader=dict(dataset=dict(part, pipeline=[dict(type="X")]))))
    more = Config(dict(base, train_dataloader=dict(dataset=dict(type="ConcatDataset", datasets=[
        part, dict(part, root="work/extra_scenes_30")]))))
    other = Config(dict(base, train_dataloader=dict(dataset=dict(type="ConcatDataset", datasets=[
        part, dict(part, root="work/extra_scenes_10")]))))
    assert pt.digest(own) == pt.digest(images_dropped)  # the pipeline is left out
    assert len({pt.digest(own), pt.digest(more), pt.digest(other)}) == 3


def test_detectors_on_the_extra_scenes_name_their_runs_apart(pt, fake_stages, tmp_path):
    """--detector-extra-scenes: the detectors get the extra set, and every DORT run around them is
    named apart from the runs around the detectors that never saw it."""
    result = _run(pt, tmp_path, "table5", extra_scenes=5, detector_extra=True)
    extra = tmp_path / "work" / "extra_scenes_5"
    assert fake_stages["detector_extra_roots"] == (extra,) and fake_stages["extra_roots"] == {(extra,)}
    assert "bevdepth_pred_extra_scenes_5_shared_seed0" in fake_stages["stages"]
    assert not any(name.endswith("extra_scenes_5_seed0") for name in fake_stages["stages"])
    assert result["meta"]["detector_extra_scenes"] is True
    assert "set the detectors trained on too" in pt.markdown(result)
    fake_stages["stages"].clear()
    _run(pt, tmp_path, "table5", extra_scenes=5)
    assert fake_stages["detector_extra_roots"] == () and "bevdepth_pred_extra_scenes_5_seed0" in fake_stages["stages"]


def test_extra_val_scores_table5_on_the_extra_scenes_val_split(pt, fake_stages, tmp_path):
    result = _run(pt, tmp_path, "table5", extra_scenes=5, extra_val=True)
    extra = tmp_path / "work" / "extra_scenes_5"
    moved = [(stage, o) for stage, o in fake_stages["evaluations"] if "val_dataloader.dataset.root" in o]
    assert len(moved) == 4 * 3   # every Table 5 variant, every seed
    assert all(o == {"val_dataloader.dataset.root": str(extra), "test_dataloader.dataset.root": str(extra)}
               for _, o in moved)
    assert "bevdepth_gt_extra_scenes_5_seed2_val_extra_scenes_5" in [stage for stage, _ in moved]
    assert result["table5_extra_val"]["gt"]["mATE_moving"] == pytest.approx([0.80, 0.81, 0.82])
    extra_val = {(c["a"], c["b"], c["metric"]): c for c in result["comparisons"] if c["table"] == "table5_extra_val"}
    gap = extra_val[("gt", "pred", "mATE_moving")]
    assert gap["mean"] == pytest.approx(-0.04) and gap["holds_2se"]   # 0.80-0.85, 0.81-0.85, 0.82-0.85
    assert "val split of the extra scenes" in pt.markdown(result)
    assert "table5_extra_val" not in _run(pt, tmp_path, "table5", extra_scenes=5)


@pytest.mark.parametrize("flag", ["--detector-extra-scenes", "--extra-val"])
def test_extra_scene_options_need_the_extra_scenes(pt, flag, capsys):
    with pytest.raises(SystemExit):
        pt.main(["--tables", "table5", flag])
    assert "give --dort-extra-scenes N" in capsys.readouterr().err


def test_a_detector_on_extra_scenes_keeps_dort_on_its_own_root(pt, tmp_path):
    """The real config builders: the detector reads its scenes then the extra ones; DORT around it
    takes its root from the detector's own scenes."""
    from dort_plugin import demo

    root, extra = tmp_path / "data", tmp_path / "work" / "extra_scenes_30"
    det_cfg = demo.detector_config(root, tmp_path / "detector", iters=1, extra_train_roots=[extra])
    parts = demo.dataset_parts(det_cfg.train_dataloader.dataset)
    assert [p["root"] for p in parts] == [str(root), str(extra)] and parts[0]["pipeline"] == parts[1]["pipeline"]
    ckpt = tmp_path / "detector" / "latest.pth"
    cfg = pt.dort_variant_config(det_cfg, ckpt, "bevdepth", "pred", 0, tmp_path, 5, [extra], shared=True)
    assert Path(cfg.work_dir) == tmp_path / "bevdepth" / "pred_extra_scenes_30_shared_seed0"
    ablation = pt.ablation_config(det_cfg, ckpt, "exact_cells", 0, tmp_path, 5, [extra], shared=True)
    assert Path(ablation.work_dir).name == "ablation_exact_cells_extra_scenes_30_shared_seed0"
    assert [p["root"] for p in demo.dataset_parts(cfg.train_dataloader.dataset)] == [str(root), str(extra)]
    assert cfg.val_dataloader.dataset.root == str(root)
    plain = demo.detector_config(root, tmp_path / "detector", iters=1)
    assert pt.digest(det_cfg) != pt.digest(plain)
