"""``report.html``: one static page with a run's table, pictures, training curves and stages.

The page has no scripts and fetches nothing from the network: images are files next to it
(relative paths), configs are folded in ``<details>`` blocks. :class:`StageLog` collects, as the
demo runs, each stage's wall-clock time, its equivalent ``dort`` command and its config; the
training curves of each trained stage are drawn from its ``log.jsonl`` when the page is written.
"""
from __future__ import annotations

import html
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

# What the demo's table columns mean, for readers who have not read the docs.
METRIC_NOTES = {
    "mAP": "mean average precision over the 10 classes (centre-distance matching), higher is better",
    "mATE": "mean translation error of the true positives, metres, lower is better",
    "mAVE": "mean velocity error of the true positives, m/s, lower is better",
    "NDS": "nuScenes detection score (mAP and the five TP errors combined), higher is better",
    "AMOTA": "average multi-object tracking accuracy over recall thresholds, higher is better",
    "mATE_moving": "mATE over ground-truth objects moving faster than 0.5 m/s only (where the static "
                   "assumption fails), lower is better",
}
PICTURE_NOTES = {
    "cameras.png": "One sample: the six cameras with the boxes projected, and a bird's-eye view of the same "
                   "sample (ego at the origin, x forward).",
    "tracks_bev.png": "Bird's-eye view of one scene up to its last frame: one colour per track id, trails of "
                      "past positions, velocity arrows, the ground truth in grey and each ID switch marked.",
    "depth_bias.png": "How wrong depth from two frames gets when moving objects are assumed static (the "
                      "error DORT's object motion removes), by object speed.",
}
STYLE = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1700px; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.7em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
img { max-width: 100%; border: 1px solid #ccc; }
pre { background: #f4f4f4; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
code { background: #f4f4f4; padding: 0 0.2em; }
.note { color: #555; }
.warning { color: #a00; border: 2px solid #a00; padding: 0.5em; white-space: pre-wrap; }
"""


@dataclass
class Stage:
    """A finished stage: ``name``, ``kind`` ('train', 'test' or other), ``seconds``, the equivalent
    ``command``, its ``config`` file and ``work_dir`` (``None`` where there is none)."""
    name: str
    kind: str
    seconds: float
    command: str = ""
    config: Path | None = None
    work_dir: Path | None = None


@dataclass
class StageLog:
    """The stages of a run in the order they finish; each call marks the end of one stage.

    Args:
        work_dir: where the report goes.
        run_args: the keyword arguments of the run (for the demo: those of ``run_demo``); the
            report states them as the equivalent ``dort demo`` command.
    """
    work_dir: Path
    run_args: dict = field(default_factory=dict)
    stages: list = field(default_factory=list)
    started: float = field(default_factory=time.time)

    def __post_init__(self):
        self.work_dir = Path(self.work_dir)
        self._last = self.started

    def _add(self, name: str, kind: str, command: str, cfg=None) -> Stage:
        now = time.time()
        config = None
        if cfg is not None:
            work = Path(cfg.work_dir)
            config = work / "config.py"
            if not config.is_file():  # training dumps it; other stages get theirs here
                work.mkdir(parents=True, exist_ok=True)
                cfg.dump(config)
        stage = Stage(name, kind, now - self._last, command, config, None if cfg is None else Path(cfg.work_dir))
        self.stages.append(stage)
        self._last = now
        return stage

    def trained(self, name: str, cfg, seed) -> Stage:
        """A training stage of ``cfg`` (its work dir holds ``config.py`` and ``log.jsonl``)."""
        work = Path(cfg.work_dir)
        return self._add(name, "train", f"dort train {work / 'config.py'} --work-dir {work} --seed {seed}", cfg)

    def evaluated(self, name: str, cfg, checkpoint) -> Stage:
        """An evaluation with tracking, as :func:`dort_plugin.demo.evaluate_stage` runs it."""
        work = Path(cfg.work_dir)
        return self._add(name, "test", f"dort test {work / 'config.py'} {checkpoint} --track "
                                       f"--out {work / 'detections.json'} --track-out {work / 'tracks.json'}", cfg)

    def done(self, name: str, command: str = "", cfg=None) -> Stage:
        """Any other stage (``command``: how to run it alone, if there is a way)."""
        return self._add(name, "other", command, cfg)

    @property
    def total_seconds(self) -> float:
        return time.time() - self.started

    def demo_command(self) -> str:
        """The ``dort demo`` command line of ``run_args`` and the exact Python call."""
        flags = {"root": "--root", "work_dir": "--work-dir", "detector_iters": "--detector-iters",
                 "dort_iters": "--dort-iters", "budget_minutes": "--budget-minutes", "scenes": "--scenes",
                 "seed": "--seed"}
        parts = ["dort demo"] + [f"{flag} {self.run_args[k]}" for k, flag in flags.items()
                                 if self.run_args.get(k) is not None]
        extra = [k for k in self.run_args if k not in flags]
        args = ", ".join(f"{k}={str(v) if isinstance(v, Path) else v!r}" for k, v in self.run_args.items())
        note = f" (no CLI flag for {', '.join(extra)})" if extra else ""
        return " ".join(parts) + f"\n# exactly, in Python{note}:\ndort_plugin.demo.run_demo({args})"


def _minutes(seconds: float) -> str:
    return f"{seconds:.1f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def _rel(path, base: Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), base.resolve())).as_posix()


def training_curves(stages, out_dir: Path, weight: float = 0.6) -> list:
    """``curves.png`` in each trained stage's work dir, and one overlay of stages logging the same
    keys (e.g. the DORT variants) in ``out_dir``; returns ``[(title, path)]``."""
    from dort_plugin.vis.curves import plot_training_logs
    from dort_plugin.vis.train_log import default_keys, read_train_log

    trained = [s for s in stages if s.kind == "train" and (s.work_dir / "log.jsonl").is_file()]
    pictures, groups = [], {}
    for stage in trained:
        plot_training_logs([stage.work_dir], stage.work_dir / "curves.png", labels=[stage.name], weight=weight)
        pictures.append((stage.name, stage.work_dir / "curves.png"))
        groups.setdefault(tuple(default_keys([read_train_log(stage.work_dir)])), []).append(stage)
    for k, group in enumerate(g for keys, g in groups.items() if keys and len(g) > 1):
        path = out_dir / f"curves_overlay_{k}.png"
        plot_training_logs([s.work_dir for s in group], path, labels=[s.name for s in group], weight=weight)
        pictures.append((" vs ".join(s.name for s in group), path))
    return pictures


def _table(rows: dict) -> str:
    cols = list(next(iter(rows.values())))
    head = "<tr><th>method</th>" + "".join(f"<th>{html.escape(c)}</th>" for c in cols) + "</tr>"
    body = "".join("<tr><td>" + html.escape(name) + "</td>" +
                   "".join(f"<td>{row[c]:.4f}</td>" for c in cols) + "</tr>" for name, row in rows.items())
    notes = "".join(f"<li><b>{html.escape(c)}</b>: {html.escape(METRIC_NOTES[c])}</li>" for c in cols
                    if c in METRIC_NOTES)
    return f"<table>{head}{body}</table><ul class='note'>{notes}</ul>"


def _figure(path, base: Path, caption: str) -> str:
    return (f"<figure><img src=\"{html.escape(_rel(path, base))}\" alt=\"{html.escape(Path(path).name)}\">"
            f"<figcaption class='note'>{html.escape(caption)}</figcaption></figure>")


def _stages(stages, base: Path) -> str:
    out = ["<table><tr><th>stage</th><th>time</th><th>equivalent command</th></tr>"]
    for s in stages:
        out.append(f"<tr><td>{html.escape(s.name)}</td><td>{_minutes(s.seconds)}</td>"
                   f"<td style='text-align:left'><code>{html.escape(s.command) or '-'}</code></td></tr>")
    out.append("</table>")
    seen = set()
    for s in stages:
        if s.config is None or s.config in seen or not s.config.is_file():
            continue
        seen.add(s.config)
        text = s.config.read_text()
        out.append(f"<details><summary>config of <b>{html.escape(s.name)}</b>: "
                   f"<a href=\"{html.escape(_rel(s.config, base))}\">{html.escape(_rel(s.config, base))}</a> "
                   f"({text.count(chr(10))} lines)</summary><pre>{html.escape(text)}</pre></details>")
    return "\n".join(out)


def write_report(out_dir, rows: dict, pictures, stages: StageLog, title: str = "DORT demo",
                 smooth: float = 0.6, warning: str = "") -> Path:
    """Writes ``out_dir/report.html`` (and the training curves it shows); returns its path.

    Args:
        out_dir: folder of the page (the pictures may lie anywhere below or beside it).
        rows: ``{method: {metric: value}}``, the results table.
        pictures: paths of the pictures to show, in order.
        stages: the run's :class:`StageLog`.
        title: page title.
        smooth: smoothing weight of the curves.
        warning: shown above the table when the run's numbers are not a result (e.g. an untrained
            detector).
    """
    out_dir = Path(out_dir)
    curves = training_curves(stages.stages, out_dir, smooth)
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{STYLE}</style></head><body>",
             f"<h1>{html.escape(title)}</h1>",
             f"<p class='note'>Written {time.strftime('%Y-%m-%d %H:%M:%S')}; the run took "
             f"{_minutes(stages.total_seconds)}. Every picture carries its own legend.</p>"]
    if stages.run_args:
        parts.append(f"<h2>Command</h2><pre>{html.escape(stages.demo_command())}</pre>")
    if rows:
        parts.append("<h2>Results</h2>")
        if warning.strip():
            parts.append(f"<p class='warning'><b>{html.escape(warning.strip())}</b></p>")
        parts.append(_table(rows))
    parts.append("<h2>Pictures</h2>")
    parts += [_figure(p, out_dir, PICTURE_NOTES.get(Path(p).name, Path(p).name)) for p in pictures]
    if curves:
        parts.append("<h2>Training curves</h2>")
        parts += [_figure(p, out_dir, f"{name}: from log.jsonl (dort plot-log)") for name, p in curves]
    parts.append("<h2>Stages</h2>" + _stages(stages.stages, out_dir))
    parts.append("</body></html>")
    path = out_dir / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
