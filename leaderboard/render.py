"""The leaderboard: ``LEADERBOARD.md`` and a static, offline HTML page with plots, from verified records.

Records are grouped by dataset (name, version, content hash), by observation profile (what the
methods saw, docs/SENSORS.md) and, because speed depends on the machine, by hardware (CPU or
GPU and device): speed figures from two machines never share a column. Within a group, one
table per track (sensor, oracle), sorted by MAE. Then, per dataset, a robustness table: every
sensor method's MAE, sign accuracy and missed contacts under every profile, side by side.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from pathlib import Path

from benchmark.formatting import ci_text, number, timed_text
from benchmark.gradients import GRADIENT_COLUMNS, gradient_rows
from benchmark.harness.fresh_draw import DRAW_KINDS
from benchmark.harness.timing import UNSTEADY_MEANING
from benchmark.planning.run import PLANNING_COLUMNS, planning_rows
from benchmark.report import (CALIBRATION_COLUMNS, CALIBRATION_MARKS, calibration_rows, calibration_warnings, code_span,
                              markdown_table, plain_text, ranking_marks)
from core.metrics import APPROACH_SPEEDS_M_S
from generators.sensors.profiles import PROFILES
from leaderboard.policy import (CALIBRATION_ALPHA, calibrated, calibration_key, draw_text, latency_ms, not_ranked,
                                observation_of, recommend, separation)
from leaderboard.streaming import COLUMNS as STREAM_COLUMNS
from leaderboard.streaming import profile_order, ranked, stream_row
from runtime.safe_sdf import alpha_mark

TRACKS = ("sensor", "oracle", "offline")
TRACK_HEADINGS = {"sensor": "sensor track", "oracle": "oracle track",
                  "offline": "offline: untimed, self-reported (values computed outside the suite, scored here)"}
COLUMNS = ("method", "MAE m", "MAE 95% CI", "vs above", "RMSE m", "P95 m", "sign %", "sign % 95% CI",
           "missed contact %", "missed contact % 95% CI", "observed MAE m", "occluded MAE m", "occluded missed contact %",
           "unsafe p99 m", "margin @ 1% m", "clearance given up m",
           *(f"separation m @ {v:g} m/s" for v in APPROACH_SPEEDS_M_S), "query ms 1K", "query ms 20K", "prepare ms", "x trimesh 1K (prep+query)", "checked", "hardware")
UNSTEADY_NOTE = f"A time marked `!` is unsteady: {UNSTEADY_MEANING}; its speed-up is as unsure."


@dataclass(frozen=True)
class Group:
    """The records of one dataset measured on one machine."""

    dataset: str          # "synthetic 1.1.0 test (20a0b218636b), 100 x 1000"
    hardware: str
    records: list[dict]
    slug: str             # file-name stem of its plots: "<dataset>-<version>-<hash8>-<k>"
    ranked: bool = True   # its records are ranked (:func:`not_ranked`), or shown under "Not ranked"


def hardware(record: dict) -> str:
    """Where a record's timing was measured, e.g. ``cpu: Intel Xeon ... (2 threads)``."""
    env, device = record["environment"], record.get("method", {}).get("device", "cpu")
    if device == "cuda":
        return f"cuda: {env.get('gpu')}"
    return f"cpu: {env.get('cpu')} ({env.get('torch_threads')} threads)"


def split_label(record: dict) -> str:
    """``synthetic 1.5.0 test (hash12), 100 x 1000``, with the sequences and subjects the frames
    come from where the record keeps them (``, 40 sequences of 10 subjects``)."""
    d = record["dataset"]
    people = f", {people_text(d)}" if "subjects" in d else ""
    return (f"{d['name']} {d['version']} {d['split']} ({d['content_hash'][:12]}), {d['frames']} x "
            f"{d['queries_per_frame']}{people}")


def people_text(counts: dict) -> str:
    """``40 sequences of 10 subjects``, from ``{"sequences": 40, "subjects": 10}``."""
    return f"{counts['sequences']} sequences of {counts['subjects']} subjects"


def dataset_label(record: dict) -> str:
    return f"{split_label(record)}, observed by {observation_of(record)}"


def filled(columns: tuple[str, ...], rows: list[list[str]]) -> tuple[tuple[str, ...], list[list[str]]]:
    """``columns`` and ``rows`` without the columns no row fills (every cell ``-``)."""
    keep = [k for k in range(len(columns)) if any(r[k] != "-" for r in rows)]
    return tuple(columns[k] for k in keep), [[r[k] for k in keep] for r in rows]


def track_of(record: dict) -> str:
    """The table a record goes in: its method's track, or ``offline`` for values computed outside
    the suite (``evaluate --predictions``), which stay apart from what the suite ran and timed."""
    return "offline" if record.get("offline") else record["method"]["track"]


def robustness(records: list[dict]) -> list[tuple[str, list[str], list[list[str]]]]:
    """Per dataset split with sensor records under more than one profile: ``(split label,
    profiles, rows)``, one row per sensor method: its name, then MAE m / sign % / missed contact
    % under each profile (``-`` where it was not measured), ordered by its ``ideal`` MAE."""
    by_split: dict[str, dict[str, dict[str, dict]]] = {}
    for r in records:
        if track_of(r) == "sensor":
            by_split.setdefault(split_label(r), {}).setdefault(r["method"]["name"], {})[observation_of(r)] = r
    out = []
    for label, methods in sorted(by_split.items()):
        profiles = [p for p in PROFILES if any(p in seen for seen in methods.values())]
        profiles += sorted({p for seen in methods.values() for p in seen} - set(profiles))
        if len(profiles) < 2:
            continue
        def rank(name: str) -> float:      # the ideal MAE; the best MAE of a method never seen under ideal
            seen = methods[name]
            return min(r["metrics"]["overall"]["mae"] for r in ([seen["ideal"]] if "ideal" in seen else seen.values()))

        order = sorted(methods, key=rank)
        rows = []
        for name in order:
            cells = [name]
            for p in profiles:
                r = methods[name].get(p)
                cells.append("-" if r is None else
                             f"{r['metrics']['overall']['mae']:.4f} / {100 * r['metrics']['overall']['sign_accuracy']:.1f} / "
                             f"{100 * r['metrics']['safety']['missed_contact_rate']:.1f}")
            rows.append(cells)
        out.append((label, profiles, rows))
    return out


NOT_RANKED_NOTE = ("Verified, and not ranked: a ranked record was scored on a withheld draw (a test split generated "
                   "after its methods were built, from a seed drawn then and revealed in the record once scoring had "
                   "finished), in a sandbox (`sandbox` or `landlock`), and is signed by this harness or was re-run "
                   "here. Each table below says which of these its records lack.")


def groups(records: list[dict]) -> list[Group]:
    """The records by dataset and machine, ranked groups first; a group's records all ranked or all not, for one reason."""
    keyed: dict[tuple, list[dict]] = {}
    for r in records:
        keyed.setdefault((not_ranked(r) or "", dataset_label(r), hardware(r)), []).append(r)
    out = []
    for k, ((why, d, h), rs) in enumerate(sorted(keyed.items())):
        ds = rs[0]["dataset"]
        out.append(Group(f"Not ranked ({why}): {d}" if why else d, h, sorted(rs, key=lambda r: r["metrics"]["overall"]["mae"]),
                         f"{ds['name']}-{ds['version']}-{ds['content_hash'][:8]}-{k}", not why))
    return out


ROBUSTNESS_NOTE = ("Each cell: MAE m / sign accuracy % / missed contacts % of one sensor method under one observation "
                   "profile (docs/SENSORS.md): ideal is whole-surface, noise-free points and exact keypoints; tof-1, "
                   "tof-2 and stereo-1 are one or two depth cameras with occlusion and noise and RGB-D-grade "
                   "keypoints; tof-1-mono has monocular-grade keypoints. Learned methods say in their records what "
                   "they were trained on.")


GENERALISATION_NOTE = ("The generalisation gap: each method's MAE m [95% CI] on the public test split, on a fresh "
                       "draw (`evaluate`'s withheld draw: a test split generated after the methods were built from a seed "
                       "that existed nowhere before, new procedural subjects and motions; the seed is in the record) and "
                       "on recorded human motion (datasets built from the real CMU and HDM05 takes in "
                       "`tests/data/mocap`), under the same observation profile, and the ratio of each to the public "
                       "MAE. A recorded-motion dataset of one take has one sequence, so its interval is that "
                       "take's alone.")
PUBLIC_DATASET = "synthetic"


def _drawn(record: dict) -> bool:
    return (record.get("draw") or {}).get("kind") in DRAW_KINDS


def generalisation(records: list[dict]) -> list[tuple[str, tuple[str, ...], list[list[str]]]]:
    """Per public procedural split and observation profile with a fresh draw or a recorded-motion
    dataset beside it: ``(label, columns, rows)``, one row per method scored on the public split
    and on at least one of the others (see :data:`GENERALISATION_NOTE`)."""
    fresh = [r for r in records if (r.get("draw") or {}).get("kind") in DRAW_KINDS]
    real = [r for r in records if r["dataset"]["name"] != PUBLIC_DATASET]
    real_names = sorted({r["dataset"]["name"] for r in real})
    out = []
    public_keys = sorted({(split_label(r), observation_of(r), r["dataset"]["content_hash"]) for r in records
                          if not _drawn(r) and r["dataset"]["name"] == PUBLIC_DATASET})
    for label, profile, content_hash in public_keys:
        def first(rs: list[dict], name: str) -> dict | None:
            return next((r for r in rs if r["method"]["name"] == name and observation_of(r) == profile), None)

        public = [r for r in records if split_label(r) == label and observation_of(r) == profile and not _drawn(r)]
        beside = [r for r in fresh if r["draw"]["public"]["content_hash"] == content_hash]
        rows = []
        for r in sorted(public, key=lambda r: r["metrics"]["overall"]["mae"]):
            others = [first(beside, r["method"]["name"])] + [first([x for x in real if x["dataset"]["name"] == n],
                                                                    r["method"]["name"]) for n in real_names]
            if not any(others):
                continue
            base = r["metrics"]["overall"]["mae"]
            cells = [_mae_cell(x) for x in [r, *others]]
            ratios = [number(None if x is None else x["metrics"]["overall"]["mae"] / base, ".2f") for x in others]
            rows.append([r["method"]["name"], *cells, *ratios])
        if rows:
            columns = ("method", "public MAE m", "fresh draw MAE m", *(f"{n} MAE m" for n in real_names),
                       "fresh / public", *(f"{n} / public" for n in real_names))
            out.append((f"{label}, observed by {profile}", columns, rows))
    return out


def _mae_cell(record: dict | None) -> str:
    if record is None:
        return "-"
    m = record["metrics"]["overall"]
    return f"{number(m['mae'], '.4f')} {ci_text(m, 'mae', '.4f')}"


HEADLINE_COLUMNS = ("camera", "use", "clearance given up m", "margin m", "test violations %",
                    f"separation m @ {APPROACH_SPEEDS_M_S[0]:g} m/s", "MAE m", "missed contact %", "query ms 1K",
                    "x trimesh 1K (prep+query)", "planning collisions")
HEADLINE_NOTE = ("Which method to use with a given camera: of the sensor-track methods calibrated under that profile, "
                 "the one that gives up the least clearance at alpha = 1 % (its calibration record's variant chosen "
                 "on val, figures on test) among those with no collision in the calibrated-margin planning run under "
                 "that profile (all of them where no such run exists, as the last column says). Its MAE, missed "
                 "contacts and speed are its result record's on the same test split. A test violation rate above alpha is marked ! "
                 "(!! where its whole 95 % interval lies above it).")


def headline(records: list[dict], studies: dict) -> list[list[str]]:
    """One row of :data:`HEADLINE_COLUMNS` per observation profile with a recommendation
    (:func:`leaderboard.policy.recommend`; :data:`HEADLINE_NOTE` says how the method is chosen)."""
    rows = []
    for c in recommend(records, studies):
        test, r = c.variant["test"], c.result
        m, s = (r["metrics"]["overall"], r["metrics"]["safety"]) if r else ({}, {})
        q = ((r or {}).get("timing") or {}).get("query", {})
        speed = ((r or {}).get("speedup") or {}).get("prepare_plus_query", {})
        rows.append([c.profile, c.calibration["method"]["name"], number(test["clearance_given_up_m"], ".4f"),
                     number(test["mean_margin_m"], ".4f"),
                     " ".join(filter(None, (number(test["violation_rate"], ".2f", 100),
                                            alpha_mark(c.variant, CALIBRATION_ALPHA)))),
                     number(None if r is None else separation(r, test["mean_margin_m"], APPROACH_SPEEDS_M_S[0]), ".3f"),
                     number(m.get("mae"), ".4f"), number(s.get("missed_contact_rate"), ".2f", 100),
                     timed_text(q.get("1000"), ".2f"), number(speed.get("1000"), ".0f"),
                     "no calibrated planning run" if c.collisions is None else f"{c.collisions} of {c.scenes} scenes"])
    return rows


def margin_latency(records: list[dict], studies: dict) -> list[tuple[str, float, float]]:
    """(name, :func:`latency_ms`, calibrated margin) of each record with both: the points of the
    margin-latency picture."""
    by_key = {calibration_key(c): c for c in studies.get("calibration", [])}
    out = []
    for r in records:
        margin, latency = calibrated(by_key.get(calibration_key(r)))[0], latency_ms(r)
        if margin is not None and latency is not None:
            out.append((r["method"]["name"], latency, margin))
    return out


def row(record: dict, mark: str = "", calibration: dict | None = None) -> list[str]:
    """The table cells of one record, in :data:`COLUMNS` order; ``mark`` is its
    :func:`benchmark.report.ranking_marks` entry, ``calibration`` the method's calibration record
    under the same dataset and observation (if any)."""
    m, s = record["metrics"]["overall"], record["metrics"]["safety"]
    seen = record["metrics"].get("visibility", {})
    margin, given_up = calibrated(calibration)
    t = record["timing"] or {}
    q = t.get("query", {})
    speed = (record.get("speedup") or {}).get("prepare_plus_query", {})
    return [record["method"]["name"], number(m["mae"], ".4f"), ci_text(m, "mae", ".4f"), mark or "-",
            number(m["rmse"], ".4f"), number(m["p95"], ".4f"),
            number(m["sign_accuracy"], ".2f", 100), ci_text(m, "sign_accuracy", ".2f", 100),
            number(s["missed_contact_rate"], ".2f", 100), ci_text(s, "missed_contact_rate", ".2f", 100),
            number(seen.get("observed", {}).get("mae"), ".4f"), number(seen.get("occluded", {}).get("mae"), ".4f"),
            number(seen.get("occluded", {}).get("missed_contact_rate"), ".2f", 100),
            number(s["overestimate_p99"], ".4f"), number(margin, ".4f"), number(given_up, ".4f"),
            *(number(separation(record, margin, v), ".3f") for v in APPROACH_SPEEDS_M_S), timed_text(q.get("1000"), ".2f"), timed_text(q.get("20000"), ".1f"), timed_text(t.get("prepare"), ".2f"),
            number(speed.get("1000"), ".0f"), checked(record), hardware(record)]


def checked(record: dict) -> str:
    """How far a row is to be trusted: where its method ran (``sandbox``, ``process``, or
    ``none``: in the harness's process, as every record from before the isolated runner),
    ``re-run`` when ``leaderboard --rerun`` reproduced it here, else ``self-reported``, and
    ``training data undeclared`` for a learned method with no training record bound to its checkpoint."""
    if record.get("offline"):
        return "offline, self-reported"
    parts = [(record.get("isolation") or {}).get("mode", "none"), "re-run" if "rerun" in record else "self-reported"]
    training = (record.get("provenance") or {}).get("training")
    if training == "undeclared" or (training is None and record["method"].get("parameter_count") is not None
                                    and not record["method"].get("training_data")):
        parts.append("training data undeclared")
    elif training == "self-reported":
        parts.append("training data self-reported")
    return ", ".join(parts)


def _margin_args(p: dict, record: dict) -> str:
    if p["margin"] != "calibrated":
        return f"--margin {p['margin']}"
    calibrated_ = [m["margin"] for m in record["methods"].values() if (m.get("margin") or {}).get("kind") == "calibrated"]
    alpha = calibrated_[0]["alpha"] if calibrated_ else CALIBRATION_ALPHA
    source = str(Path(calibrated_[0]["source"]).parent) if calibrated_ else "DIR"
    return f"--margin calibrated --calibration {source} --alpha {alpha:g}"


@dataclass(frozen=True)
class Section:
    """A table of the leaderboard beside the accuracy tables: a heading, a note, its columns and rows."""

    heading: str
    note: str
    columns: tuple[str, ...]
    rows: list[list[str]]


def planning_section(record: dict) -> Section:
    p = record["protocol"]
    margin = "calibrated margins" if p["margin"] == "calibrated" else f"margin {p['margin']} m"
    heading = (f"Motion planning: {p['robot']}, {p['scenes']} scenes (seed {p['seed']}), {p['person']}, "
               f"observed by {p.get('observation', 'ideal')}, {p['planner']}, {margin}, {draw_text(record)}")
    note = (f"Hardware: {hardware(record)}. Reproduce: `python cli.py plan --method {','.join(record['methods'])} "
            f"--scenes {p['scenes']} --public-split --seed {p['seed']} --planner {p['planner']} --observation "
            f"{p.get('observation', 'ideal')} {_margin_args(p, record)} --out FILE.json` (the same scenes, now public). "
            "Success: the goal reached with no executed step penetrating the body (exact ground truth on the true "
            "mesh); planning records have no predictions to recompute, so they are checked against their schema only. "
            "The methods run in the harness's process: a planning record is never ranked, and the headline reads "
            "only the runs on withheld scenes.")
    return Section(heading, note, PLANNING_COLUMNS, planning_rows(record))


def gradient_section(record: dict) -> Section:
    d, p = record["dataset"], record["protocol"]
    heading = (f"Gradients: {d['name']} {d['version']} {d['split']} ({d['content_hash'][:12]}), {d['frames']} x "
               f"{d['queries_per_frame']}, observed by {d['observation']}, {draw_text(record)}")
    note = (f"Hardware: {hardware(record)}. Angle (degrees) between a method's SDF gradient and the exact one (the "
            "unit vector from the nearest point of the true mesh), per band of the true distance; `gradient`: the "
            f"method's own (analytic or autograd) or central differences ({1000 * p['central_difference_step_m']:g} mm "
            "steps). `x query`: median gradient time over median query time at 1K points, same frames and points. "
            f"Reproduce: `python cli.py gradients --method {','.join(record['methods'])} --frames {d['frames']} "
            f"--observation {d['observation']} --data DIR --out FILE.json`. Schema-checked only (no predictions stored).")
    return Section(heading, note, GRADIENT_COLUMNS, gradient_rows(record))


def _people(record: dict, split: str) -> str:
    """`` (40 sequences of 10 subjects)``: where a calibration record's ``split`` frames come from, if it says."""
    p = record["dataset"].get("people", {}).get(split)
    return f" ({people_text(p)})" if p else ""


def calibration_sections(records: list[dict]) -> list[Section]:
    """One table per dataset, observation and alpha, every method's variants."""
    keyed: dict[tuple, list[dict]] = {}
    for r in records:
        d = r["dataset"]
        keyed.setdefault((not_ranked(r) or "", d["name"], d["version"], d["content_hash"], d["observation"]), []).append(r)
    out = []
    for (why, name, version, content_hash, observation), rs in sorted(keyed.items()):
        rs = sorted(rs, key=lambda r: r["method"]["name"])
        p = rs[0]["protocol"]
        for alpha in p["alphas"]:
            out.append(Section(
                f"{f'Not ranked ({why}): ' if why else ''}Safety margins at alpha = {100 * alpha:g} %: {name} {version} "
                f"({content_hash[:12]}), observed by {observation}",
                f"Split-conformal calibration (core/conformal.py) on {p['calibration_frames']} val frames"
                f"{_people(rs[0], 'val')} x {p['queries_per_frame']} queries, checked on {p['test_frames']} test frames"
                f"{_people(rs[0], 'test')}: the violation is pred - "
                f"margin > gt within {p['safety_range_m']} m of the body; the clearance given up is the mean of gt - "
                "(pred - margin) there; 95 % CIs over test sequences. Every figure recomputed from the predictions "
                f"stored beside the record. Reproduce: `python cli.py calibrate --method NAME --data DIR "
                f"--observation {observation} --out DIR/calibration`. {CALIBRATION_MARKS}."
                + "".join(f" {w}." for w in calibration_warnings(rs, alpha)),
                CALIBRATION_COLUMNS, calibration_rows(rs, alpha)))
    return out


STREAM_NOTE = ("The streaming track (docs/streaming.md): every take replayed in time order through the method; every "
               "figure recomputed from the answers stored beside the record and the contiguous set. Columns as on the "
               "track's page (docs/results/streaming.md).")


def stream_sections(records: list[dict]) -> list[Section]:
    """One table per contiguous set and observation profile of the verified stream records."""
    keyed: dict[tuple, list[dict]] = {}
    for r in records:
        d = r["dataset"]
        keyed.setdefault((d["name"], d["version"], d["content_hash"], d["observation"]), []).append(r)
    out = []
    for (name, version, content_hash, profile), rs in sorted(keyed.items(),
                                                              key=lambda kv: (kv[0][:3], profile_order(kv[0][3]))):
        rows = [[cells[0].strip("`"), *cells[1:]] for cells in map(stream_row, ranked(rs))]
        out.append(Section(f"Streaming: {name} {version} ({content_hash[:12]}), observed by {profile}, "
                           f"{draw_text(rs[0])}", STREAM_NOTE, STREAM_COLUMNS, rows))
    return out


def sections(studies: dict) -> list[Section]:
    """The tables of the calibration, gradient, planning and stream records, in that order."""
    return (calibration_sections(studies.get("calibration", [])) + [gradient_section(r) for r in studies.get("gradients", [])]
            + [planning_section(r) for r in studies.get("planning", [])] + stream_sections(studies.get("stream", [])))


def markdown(all_groups: list[Group], skipped: list[tuple[Path, str]], studies: dict | None = None) -> str:
    studies = studies or {}
    by_key = {calibration_key(r): r for r in studies.get("calibration", [])}
    lines = ["# HumanSDF Bench leaderboard", "",
             "Rendered by `python cli.py leaderboard` from the verified records in `leaderboard/results/` "
             "(metrics recomputed from each record's predictions and its dataset). "
             "`x trimesh`: trimesh-gt's prepare + query time over the method's, same run. "
             f"{UNSTEADY_NOTE} "
             "`observed` / `occluded`: the points whose nearest body surface some camera of the profile saw in that "
             "frame, and the rest (generators/visibility.py; in records measured since). "
             "`unsafe p99`: 99th percentile of the clearance overestimate within 25 cm of the body. "
             "`margin @ 1%` and `clearance given up`: the method's calibrated safety margin (the variant chosen on "
             "val; its mean over the test points) and the clearance it costs, from its calibration record. "
             "`separation @ v`: what the method costs a robot in separation from a person approaching at v "
             "(ISO 13855: 1.6 m/s walking, 2.0 m/s for a hand within 0.5 m): that margin plus v times the method's "
             "answer time for a frame (median prepare + median query of 1,000 points). "
             "95% CI: bootstrap over the test sequences (1,000 replicates); `vs above` is `≈` where the MAE "
             "interval overlaps that of the method ranked above, so the data do not resolve their order. "
             "`checked`: where the method ran (`sandbox` or `process`: a process of its own, timed from the harness's "
             "side of the channel; `none`: inside the harness, as every record from before the isolated runner) and "
             "whether `leaderboard --rerun` reproduced the row on this machine (`re-run`) or not (`self-reported`).",
             ""]
    ranked = [r for g in all_groups if g.ranked for r in g.records]
    top = headline(ranked, studies) if ranked else []
    if top:
        lines += ["## Which method for which camera", "", HEADLINE_NOTE, ""]
        lines += markdown_table(HEADLINE_COLUMNS, top, code_first=False) + [""]
    if not any(g.ranked for g in all_groups):
        lines += ["## Ranked", "", "No record here is ranked yet: every one is listed under Not ranked below.", ""]
    for g in all_groups:
        if not g.ranked and g is next(x for x in all_groups if not x.ranked):
            lines += ["## Not ranked", "", NOT_RANKED_NOTE, ""]
        for track in TRACKS:
            rs = [r for r in g.records if track_of(r) == track]
            if not rs:
                continue
            lines += [f"## {plain_text(g.dataset)}: {TRACK_HEADINGS[track]}", "", f"Hardware: {plain_text(g.hardware)}", ""]
            lines += markdown_table(*filled(COLUMNS[:-1], [row(r, mark, by_key.get(calibration_key(r)))[:-1]
                                                           for r, mark in zip(rs, ranking_marks(rs))]), code_first=True)
            lines.append("")
    for label, profiles, rows in robustness([r for g in all_groups for r in g.records]):
        lines += [f"## Robustness: {plain_text(label)}", "", ROBUSTNESS_NOTE, ""]
        lines += markdown_table(("method", *profiles), rows, code_first=True)
        lines.append("")
    for label, columns, rows in generalisation([r for g in all_groups for r in g.records]):
        lines += [f"## Generalisation: {plain_text(label)}", "", GENERALISATION_NOTE, ""]
        lines += markdown_table(columns, rows, code_first=True)
        lines.append("")
    for section in sections(studies):
        lines += [f"## {plain_text(section.heading)}", "", plain_text(section.note), ""]
        lines += markdown_table(section.columns, section.rows) + [""]
    if skipped:
        lines += ["## Not rendered", ""] + [f"- {code_span(p.name)}: {plain_text(why)}" for p, why in skipped] + [""]
    return "\n".join(lines)


SORT_SCRIPT = """<script>
document.querySelectorAll("table.board th").forEach(function (th, col) {
  th.onclick = function () {
    var body = th.closest("table").tBodies[0], rows = Array.from(body.rows), up = th.dataset.up !== "1";
    var key = function (r) { var t = r.cells[th.cellIndex].textContent, n = parseFloat(t); return isNaN(n) ? t : n; };
    rows.sort(function (a, b) { var x = key(a), y = key(b); return (x > y ? 1 : x < y ? -1 : 0) * (up ? 1 : -1); });
    th.dataset.up = up ? "1" : "0"; rows.forEach(function (r) { body.appendChild(r); });
  };
});
window.addEventListener("load", function () {
  var imgs = Array.from(document.images);
  document.body.dataset.imagesLoaded = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.dataset.imagesTotal = imgs.length;
});
</script>"""


def _html_table(columns, rows) -> str:
    e = html.escape
    return ("<table class=board><thead><tr>" + "".join(f"<th>{e(c)}</th>" for c in columns) + "</tr></thead><tbody>"
            + "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows) + "</tbody></table>")


def page(all_groups: list[Group], plot_files: dict[str, dict[str, str]], skipped: list[tuple[Path, str]],
         studies: dict | None = None) -> str:
    e = html.escape
    studies = studies or {}
    by_key = {calibration_key(r): r for r in studies.get("calibration", [])}
    parts = ["<!doctype html><html lang=en><head><meta charset=utf-8><title>HumanSDF Bench leaderboard</title>",
             "<style>body{font:14px sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse;margin:1em 0}"
             "td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}td:first-child,th:first-child{text-align:left}"
             "th{cursor:pointer;background:#f3f3f3}img{max-width:48%;margin:0.5%}</style></head><body>",
             "<h1>HumanSDF Bench leaderboard</h1><p>Verified records only: every metric recomputed from the stored "
             f"predictions and the dataset. Click a column to sort. {e(UNSTEADY_NOTE)}</p>"]
    ranked = [r for g in all_groups if g.ranked for r in g.records]
    top = headline(ranked, studies) if ranked else []
    if top:
        parts.append(f"<h2>Which method for which camera</h2><p>{e(HEADLINE_NOTE)}</p>" + _html_table(HEADLINE_COLUMNS, top))
    for g in all_groups:
        parts.append(f"<h2>{e(g.dataset)}</h2><p>Hardware: {e(g.hardware)}</p>")
        for track in TRACKS:
            rs = [r for r in g.records if track_of(r) == track]
            if not rs:
                continue
            parts.append(f"<h3>{e(TRACK_HEADINGS[track])}</h3>" + _html_table(*filled(COLUMNS[:-1], [
                row(r, mark, by_key.get(calibration_key(r)))[:-1] for r, mark in zip(rs, ranking_marks(rs))])))
        parts += [f'<a href="{e(f)}" title="{e(title)}: full size"><img src="{e(f)}" alt="{e(title)}"></a>'
                  for title, f in plot_files[g.slug].items()]
    for label, profiles, rows in robustness([r for g in all_groups for r in g.records]):
        parts.append(f"<h2>Robustness: {e(label)}</h2><p>{e(ROBUSTNESS_NOTE)}</p>" + _html_table(("method", *profiles), rows))
    for label, columns, rows in generalisation([r for g in all_groups for r in g.records]):
        parts.append(f"<h2>Generalisation: {e(label)}</h2><p>{e(GENERALISATION_NOTE)}</p>" + _html_table(columns, rows))
    for section in sections(studies):
        parts.append(f"<h2>{e(section.heading)}</h2><p>{e(section.note)}</p>" + _html_table(section.columns, section.rows))
    if skipped:
        parts.append("<h2>Not rendered</h2><ul>" + "".join(f"<li>{e(p.name)}: {e(why)}</li>" for p, why in skipped)
                     + "</ul>")
    parts.append(SORT_SCRIPT + "</body></html>")
    return "\n".join(parts)
