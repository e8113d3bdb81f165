"""``python cli.py leaderboard``: verify every record under a results folder, render the verified ones."""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from benchmark.harness.record_kinds import kind_of
from benchmark.harness.records import read_predictions
from benchmark.stream_record import stream_memo
from core.errors import UserError
from core.files import atomic_write
from dataset.frames import EvalSet, load_eval_set
from leaderboard.render import groups, margin_latency, markdown, page
from leaderboard.rerun import rerun_record
from leaderboard.verify import read_record, seal_problems, verify_record
from pictures.board import board_plots, margin_latency_plot
from pictures.method_slices import dataset_of, method_slices

SITE_FILES = ("index.html", "LEADERBOARD.md")


@dataclass
class Built:
    """What was rendered and what was not (with the reason)."""

    rendered: list[Path] = field(default_factory=list)
    skipped: list[tuple[Path, str]] = field(default_factory=list)
    markdown: Path | None = None
    page: Path | None = None


def record_files(results: Path) -> list[Path]:
    """The result records under ``results`` (JSON files with a ``record_version``; benchmark
    outputs and other JSON are not records)."""
    if not Path(results).is_dir():
        raise UserError(f"--results {results} is not a directory of result records")
    out = []
    for p in sorted(Path(results).rglob("*.json")):
        try:
            head = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            out.append(p)                       # unreadable: verify_record reports it
            continue
        if isinstance(head, dict) and "record_version" in head:
            out.append(p)
    return out


def datasets_by_hash(data_dirs: list[Path]) -> dict[str, Path]:
    """Each dataset given, by content hash: a dataset directory, or a folder of withheld draws
    (``evaluate --draw-dir``: every ``seed-S/<dataset>/<version>`` in it)."""
    found = {}
    for d in data_dirs:
        card = Path(d) / "dataset.json"
        cards = [card] if card.exists() else sorted(Path(d).glob("seed-*/*/*/dataset.json"))
        if not cards:
            raise UserError(f"--data {d} is not a dataset directory (no dataset.json) nor a folder of draws "
                            "(seed-S/<dataset>/<version>); give DIR/<dataset>/<version>")
        for c in cards:
            found[json.loads(c.read_text())["content_hash"]] = c.parent
    return found


def eval_set_memo():
    """:func:`dataset.frames.load_eval_set` remembering what it read: records of one dataset,
    split, profile and protocol (every method of a run) share their frames, read once."""
    read: dict[tuple, EvalSet] = {}

    def load(root: Path, **options) -> EvalSet:
        key = (str(Path(root).resolve()), tuple(sorted(options.items())))
        if key not in read:
            read[key] = load_eval_set(root, **options)
        return read[key]
    return load


def isolation_of(record: dict) -> str:
    """Where a record's method ran (records from before the isolated runner ran in-process: ``none``)."""
    return (record.get("isolation") or {}).get("mode", "none")


def build_leaderboard(results: Path, data_dirs: list[Path], out: Path, markdown_path: Path | None = None,
                      log=lambda _: None, allow_unisolated: bool = False, rerun: bool = False) -> Built:
    """Verify each record against its dataset (matched by content hash among ``data_dirs``),
    write ``out/index.html`` with its plots and ``markdown_path`` (default ``out/LEADERBOARD.md``).
    A result record whose method ran in the harness's process (isolation ``none``) is skipped
    unless ``allow_unisolated``; with ``rerun``, each result record's method is run again
    (:func:`leaderboard.rerun.rerun_record`) and a record it does not reproduce is skipped."""
    out = Path(out)
    if out.exists() and any(not (p.is_file() and (p.suffix == ".png" or p.name in SITE_FILES)) for p in out.iterdir()):
        raise UserError(f"--out {out} holds files other than a rendered leaderboard; give an empty or new folder")
    by_hash = datasets_by_hash(data_dirs)
    load, streams = eval_set_memo(), stream_memo()
    built, verified, studies = Built(), [], {"planning": [], "gradients": [], "calibration": [], "stream": []}
    slices: dict[int, object] = {}
    for path in record_files(results):
        record, problems = read_record(path)
        if problems:
            built.skipped.append((path, "; ".join(problems[:3])))
            continue
        kind = record.get("kind")
        if seal_problems(record):
            built.skipped.append((path, seal_problems(record)[0]))
            continue
        if not kind_of(record).recomputed:      # no answers stored to recompute: schema-checked, shown as measured
            studies[kind].append(record)
            built.rendered.append(path)
            continue
        d = record["dataset"]
        if kind is None and isolation_of(record) == "none" and not record.get("offline") and not allow_unisolated:
            built.skipped.append((path, "its method ran in the harness's process (isolation none): evaluate it "
                                        "again isolated, or render with --allow-unisolated"))
            continue
        if d["content_hash"] not in by_hash:
            built.skipped.append((path, f"its dataset {d['name']} {d['version']} ({d['content_hash'][:12]}) was not "
                                        "given with --data"))
            continue
        try:
            checked = verify_record(path, by_hash[d["content_hash"]], load, streams)
            record, problems = checked.record, checked.problems
        except UserError as exc:                 # its dataset cannot be read as the record needs: this record alone
            problems = [str(exc)]
        if not problems and kind is None and rerun and not record.get("offline"):   # offline: nothing to run
            again = rerun_record(path, record, by_hash[d["content_hash"]])
            problems, record = again.problems, {**record, "rerun": {"frames": again.frames, "speedup": again.speedup}}
        if problems:
            built.skipped.append((path, "; ".join(problems[:3])))
            continue
        (studies[kind] if kind in ("calibration", "stream") else verified).append(record)
        built.rendered.append(path)
        if kind is None and record.get("slice"):        # verified: its predictions file is the one it names
            stored, _ = read_predictions(path.parent / record["predictions"]["file"], ("slice_pred",))
            if stored is not None:
                slices[id(record)] = stored["slice_pred"]
    for p, why in built.skipped:
        log(f"skipped {p}: {why}")
    all_groups = groups(verified)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))   # ours alone: no user folder is touched
    staging.chmod(0o755)
    try:
        text = _stage(all_groups, built.skipped, studies, by_hash, slices, staging, log)
        shutil.rmtree(out, ignore_errors=True)          # the page and its plots replace the old ones at once
        staging.rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    built.page, built.markdown = out / "index.html", out / "LEADERBOARD.md"
    if markdown_path:
        built.markdown = Path(markdown_path)
        atomic_write(built.markdown, text)
    return built


def _stage(all_groups: list, skipped: list, studies: dict, by_hash: dict[str, Path], slices: dict, staging: Path,
           log) -> bytes:
    """Draw the plots and the slices (from the answers stored with the records, ``slices``: no
    method's code is run or imported) and write ``LEADERBOARD.md`` and ``index.html`` into
    ``staging``; returns the Markdown."""
    plot_files = {g.slug: board_plots(g.records, g.slug, staging) for g in all_groups}
    for g in all_groups:
        dataset = dataset_of(g.records, by_hash)
        drawn = method_slices(g.records, slices, dataset, staging / f"{g.slug}-slices.png", log) if dataset else None
        if drawn:
            plot_files[g.slug]["Each method's field: a frontal slice through one test body"] = drawn
        costs = margin_latency(g.records, studies)
        if costs:
            plot_files[g.slug]["Margin against latency"] = margin_latency_plot(costs, staging / f"{g.slug}-latency.png")
    text = markdown(all_groups, skipped, studies).encode()
    atomic_write(staging / "LEADERBOARD.md", text)
    atomic_write(staging / "index.html", page(all_groups, plot_files, skipped, studies).encode())
    return text
