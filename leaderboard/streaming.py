"""The streaming track's tables, rendered from its records alone (``python cli.py stream
--render-only --markdown FILE``): one table per observation profile, and each method that
remembers against its per-frame parent, with intervals."""

from __future__ import annotations

import json
from pathlib import Path

from benchmark.formatting import after, number
from benchmark.harness.fresh_draw import ranked_draw
from core.metrics import APPROACH_SPEEDS_M_S
from generators.sensors.profiles import PROFILES
from leaderboard.policy import draw_text, not_ranked
from pictures.board import margin_latency_plot

COLUMNS = ("method", "MAE m [95 % CI]", "observed / occluded MAE m", "missed contacts %", "lag ms", "ghost L",
           "jitter mm", f"separation @ {APPROACH_SPEEDS_M_S[0]:g} m/s m", "clearance given up m [95 % CI]",
           "update + query ms")
PAIRED_COLUMNS = ("camera", "method", "parent", "MAE difference m [95 % CI]", "within 25 cm m [95 % CI]",
                  "ghost difference L [95 % CI]", "clearance given up m [95 % CI]: method / parent",
                  "missed contacts % [95 % CI]: method / parent")


def read_stream_records(root: Path) -> list[dict]:
    """Every streaming record under ``root`` (``<observation>/<method>.json``), sorted by path."""
    return [json.loads(p.read_text()) for p in sorted(Path(root).glob("*/*.json"))]


def stream_row(r: dict) -> list[str]:
    """One record's cells of :data:`COLUMNS`."""
    name = f"`{r['method']['name']}`"
    if r["status"] != "ok":
        return [name, f"failed: {r['error']}"] + [""] * (len(COLUMNS) - 2)
    m, motion, cal = r["metrics"], r["motion"], r["calibration"]
    vis = m.get("visibility")
    seen = f"{number(vis['observed']['mae'], '.4f')} / {number(vis['occluded']['mae'], '.4f')}" if vis else "-"
    return [name, f"{m['overall']['mae']:.4f}{after(m['overall'].get('ci95', {}).get('mae'), '.4f')}", seen,
            number(m["safety"]["missed_contact_rate"], ".2f", 100), number(motion["lag"]["lag_ms"], ".0f"),
            number(motion["ghost"]["ghost_volume_l"], ".2f"), number(motion["jitter"]["jitter_m"], ".1f", 1000),
            number(r["separation_m"][f"{APPROACH_SPEEDS_M_S[0]:g}"], ".4f"),
            f"{number(cal['clearance_given_up_m'], '.4f')}{after(cal['clearance_given_up_ci95'], '.4f')}",
            f"{r['timing']['update']['median_ms']:.2f} + {r['timing']['query']['median_ms']:.2f}"]


def ranked(records: list[dict]) -> list[dict]:
    """One profile's records in table order: the least clearance given up first, failures last."""
    return sorted(records, key=lambda r: (r["status"] != "ok", (r.get("calibration") or {}).get("clearance_given_up_m")
                                          or float("inf"), r["method"]["name"]))


def profile_order(name: str) -> int:
    """Where profile ``name`` stands in the tables (the order of :data:`PROFILES`)."""
    return list(PROFILES).index(name) if name in PROFILES else len(PROFILES)


def _table(columns, rows) -> list[str]:
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)] + ["| " + " | ".join(r) + " |" for r in rows]


def picture_names(records: list[dict]) -> dict[str, str]:
    """The margin-latency picture of each profile with a finished record: profile -> file name."""
    return {p: f"streaming-margin-latency-{p}.png" for p in sorted({r["dataset"]["observation"] for r in records
                                                                     if r["status"] == "ok"}, key=profile_order)}


def write_pictures(records: list[dict], folder: Path) -> list[Path]:
    """Draw :func:`picture_names`' pictures into ``folder``: per profile, each finished method's
    calibrated margin against its update + query time, with lines of equal separation cost."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for profile, name in picture_names(records).items():
        points = [(r["method"]["name"], r["timing"]["latency_ms"], r["calibration"]["margin_m"]) for r in records
                  if r["status"] == "ok" and r["dataset"]["observation"] == profile]
        margin_latency_plot(points, folder / name, latency="update + query of 1,000 points on a stream")
        out.append(folder / name)
    return out


def streaming_markdown(records: list[dict]) -> str:
    """The streaming track's page: per profile, every method (the best clearance given up
    first, failures last) and the margin-latency picture (:func:`write_pictures`, beside the
    page), then the paired comparisons."""
    if not records:
        return "# Streaming track\n\nNo streaming records yet: run `python cli.py stream` (docs/streaming.md).\n"
    first = records[0]
    lines = ["# Streaming track", "",
             f"Rendered from the records in `leaderboard/streaming/` by `python cli.py stream --render-only --markdown "
             f"docs/results/streaming.md`. Data: `{first['dataset']['name']}` {first['dataset']['version']} "
             f"(content hash `{first['dataset']['content_hash'][:12]}`), split `{first['dataset']['split']}`: "
             f"{first['protocol']['takes']} takes, {first['dataset']['frames']} frames at {first['protocol']['fps']:g} Hz, "
             f"{first['dataset']['queries_per_frame']} queries per frame; margins fitted on the "
             f"`{first['calibration_dataset']['split']}` split's {first['calibration_dataset']['takes']} takes. "
             f"Scored on: {draw_text(first)}"
             + (f"; not ranked: {not_ranked(first)}" if ranked_draw(first) and not_ranked(first) else "") + ".", "",
             "Columns: MAE over every frame's queries (95 % interval over takes); MAE of the queries whose nearest body "
             "surface some camera saw / did not see; missed contacts: points inside the body called outside; lag: the "
             "shift of the ground truth in time that the answers match best (positive: behind the body); ghost: litres "
             "of the space the body left in the last 0.5 s still called inside, per frame; jitter: RMS frame-to-frame "
             "change of the error at fixed points within 25 cm of the body; separation: the calibrated margin at "
             f"alpha = 1 % plus {APPROACH_SPEEDS_M_S[0]:g} m/s x (update + query); clearance given up: the mean of "
             "gt - (pred - margin) within 25 cm (the variant chosen on val, test figures); update + query: harness-side "
             "medians, ms.", ""]
    return "\n".join(lines + stream_tables(records, picture_names(records)))


def stream_tables(records: list[dict], pictures: dict[str, str] | None = None, level: int = 2) -> list[str]:
    """The lines of the track's tables: per profile every method (the best clearance given up
    first, failures last), with its margin-latency picture where ``pictures`` names one, then the
    paired comparisons; headings at ``level``."""
    pictures, mark, lines = pictures or {}, "#" * level, []
    by_profile: dict[str, list[dict]] = {}
    for r in records:
        by_profile.setdefault(r["dataset"]["observation"], []).append(r)
    for profile in sorted(by_profile, key=profile_order):
        lines += [f"{mark} `{profile}`", ""] + _table(COLUMNS, [stream_row(r) for r in ranked(by_profile[profile])]) + [""]
        if profile in pictures:
            lines += [f"![{profile}: calibrated margin against update + query time, lines of equal separation cost]"
                      f"({pictures[profile]})", ""]
    paired = [r for r in records if r["status"] == "ok" and r.get("against_parent")]
    if paired:
        done = {(r["dataset"]["observation"], r["method"]["name"]): r for r in records if r["status"] == "ok"}

        def given(key) -> str:
            c = done[key]["calibration"] if key in done else None
            return "-" if c is None else f"{c['clearance_given_up_m']:.4f}{after(c['clearance_given_up_ci95'], '.4f')}"

        def missed(key) -> str:
            s = done[key]["metrics"]["safety"] if key in done else None
            ci = (s or {}).get("ci95", {}).get("missed_contact_rate")
            return "-" if s is None else f"{100 * s['missed_contact_rate']:.2f}" + (
                f" [{100 * ci[0]:.2f}, {100 * ci[1]:.2f}]" if ci else "")
        rows = []
        for r in sorted(paired, key=lambda r: (profile_order(r["dataset"]["observation"]), r["method"]["name"])):
            p, obs = r["against_parent"], r["dataset"]["observation"]
            rows.append([f"`{obs}`", f"`{r['method']['name']}`", f"`{p['parent']}`",
                         f"{p['mae_difference_m']:+.4f}{after(p['mae_difference_ci95'], '+.4f')}",
                         f"{p['near_mae_difference_m']:+.4f}{after(p['near_mae_difference_ci95'], '+.4f')}",
                         f"{number(p['ghost_difference_l'], '+.2f')}{after(p['ghost_difference_ci95'], '+.2f')}",
                         f"{given((obs, r['method']['name']))} / {given((obs, p['parent']))}",
                         f"{missed((obs, r['method']['name']))} / {missed((obs, p['parent']))}"])
        lines += [f"{mark} Remembering against the per-frame parent", "",
                  "Paired over the same takes: the method's figure less its parent's (negative: the method is better), "
                  "with the 95 % interval of the difference over takes; then both methods' clearance given up and "
                  "missed contacts, each with its own interval.", ""] + _table(PAIRED_COLUMNS, rows) + [""]
    return lines

