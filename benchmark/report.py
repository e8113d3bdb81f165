"""Console tables of a run's results: accuracy and safety, then timing and speed-ups."""

from __future__ import annotations

import re

from benchmark.formatting import ci_text, number, timed_text
from benchmark.harness.timing import UNSTEADY_MEANING, unsteady
from core.intervals import separated
from runtime.safe_sdf import PRED_BANDS, alpha_mark, best_variant, thin_val_warning


def plain_text(text) -> str:
    """``text`` safe on one Markdown line or in a table cell, whatever a record holds: runs of
    white space (line breaks included) become one space, ``|`` is escaped, ``&`` and ``<``
    become entities, so no HTML tag or entity can start (``>`` alone opens nothing), and no link,
    image or bare-URL autolink can form (``](``, ``![`` and ``://`` are broken up)."""
    text = " ".join(str(text).split()).replace("&", "&amp;").replace("<", "&lt;")
    text = text.replace("](", "]\\(").replace("![", "!\\[").replace("://", ":&#47;&#47;").replace("www.", "www&#46;")
    return text.replace("|", "\\|")


def code_span(text) -> str:
    """``text`` as an inline code span on one line, whatever backticks it holds (the fence is one
    longer than its longest run of them), ``|`` escaped for tables."""
    text = " ".join(str(text).split()).replace("|", "\\|")
    longest = max((len(run) for run in re.findall(r"`+", text)), default=0)
    pad = " " if longest else ""
    return f"{'`' * (longest + 1)}{pad}{text}{pad}{'`' * (longest + 1)}"


def markdown_table(columns, rows, code_first: bool = False) -> list[str]:
    """A markdown table's lines, every cell made safe (:func:`plain_text`; the first cell of each
    row a :func:`code_span` with ``code_first``)."""
    return (["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
            + ["| " + " | ".join(code_span(c) if code_first and i == 0 else plain_text(c) for i, c in enumerate(r))
               + " |" for r in rows])


def stages_markdown(stages: list[dict]) -> list[str]:
    """The lines of a profiler's stage table (``benchmark.harness.timing.StageRow`` as dicts) in Markdown."""
    return markdown_table(("stage", "per", "median ms", "p90 ms"),
                          [[r["stage"], r["per"], f"{r['median_ms']:.3f}", f"{r['p90_ms']:.3f}"] for r in stages])


def ranking_marks(records: list[dict], key: str = "mae") -> list[str]:
    """For records in ranking order (best first): ``≈`` where a record's interval of the overall
    ``key`` overlaps the one ranked just above it (the order of the two is not resolved by the
    data), else an empty string."""
    marks, above = [], None
    for r in records:
        ci = (r["metrics"]["overall"].get("ci95") or {}).get(key)
        marks.append("" if above is None or separated(above, ci) else "≈")
        above = ci
    return marks


def by_mae(records: list[dict]) -> list[dict]:
    """Finished records, best overall MAE first."""
    return sorted((r for r in records if r["status"] == "ok"), key=lambda r: r["metrics"]["overall"]["mae"])


def accuracy_table(records: list[dict]) -> str:
    """Console table, best MAE first, with the MAE's 95 % interval over test sequences; ``≈``
    marks a method whose interval overlaps the one above (a ranking the data do not resolve)."""
    head = (f"{'method':<18} {'track':<6} {'MAE m':>8} {'MAE 95% CI':>18}   {'RMSE m':>8} {'P95 m':>8} {'sign %':>7} "
            f"{'<1cm MAE':>9} {'missed %':>9} {'over p99':>9} {'cons. m':>8}")
    lines = [head, "-" * len(head)]
    ranked = by_mae(records)
    for r, mark in zip(ranked, ranking_marks(ranked)):
        name = r["method"]["name"]
        m, s = r["metrics"]["overall"], r["metrics"]["safety"]
        lines.append(f"{name:<18} {r['method']['track']:<6} {number(m['mae'], '8.4f')} {ci_text(m, 'mae', '.4f'):>18} "
                     f"{mark:<1} {number(m['rmse'], '8.4f')} "
                     f"{number(m['p95'], '8.4f')} {number(m['sign_accuracy'], '7.2f', 100)} "
                     f"{number(r['metrics']['per_band']['lt_1cm']['mae'], '9.4f')} "
                     f"{number(s['missed_contact_rate'], '9.2f', 100)} {number(s['overestimate_p99'], '9.4f')} "
                     f"{number(s['conservativeness'], '8.4f')}")
    lines += [f"{r['method']['name']:<18} FAILED: {r['error']}" for r in records if r["status"] != "ok"]
    if ranked:
        lines.append("(95% CI: bootstrap over test sequences; ≈: not separated from the method above)")
    return "\n".join(lines)


def timing_table(records: list[dict]) -> str:
    timed = [r for r in records if r["status"] == "ok" and r["timing"]]
    if not timed:
        return ""
    sizes = list(timed[0]["timing"]["query"])
    head = f"{'method':<18} {'prepare ms':>11} " + " ".join(f"{'q' + s + ' ms':>11}" for s in sizes) \
        + " " + " ".join(f"{'x' + s:>9}" for s in sizes) + "   runs (prepare/query)"
    lines = [head, "-" * len(head)]
    for r in timed:
        t = r["timing"]
        speed = (r["speedup"] or {}).get("query", {})
        runs = "/".join(str(t["query"][s]["runs"]) for s in sizes)
        lines.append(f"{r['method']['name']:<18} {timed_text(t['prepare'], '.2f'):>11} "
                     + " ".join(f"{timed_text(t['query'][s], '.2f'):>11}" for s in sizes) + " "
                     + " ".join(f"{number(speed.get(s), '9.1f')}" for s in sizes)
                     + f"   {t['prepare']['runs']}/{runs} ({t['clock']}, {t['device']})")
    legend = "\n(x N: median query time of trimesh-gt / the method's, same run)"
    if any(unsteady(st) for r in timed for st in (r["timing"]["prepare"], *r["timing"]["query"].values())):
        legend += f"\n(!: unsteady, {UNSTEADY_MEANING})"
    return "\n".join(lines) + legend


CALIBRATION_COLUMNS = ("method", "observation", "variant", "margin m", "mean margin m", "test violations %",
                       "violations 95% CI", "clearance given up m", "given up 95% CI", "missed contact %")


def margin_text(variant: str, block: dict) -> str:
    """The fitted margin: one number, one per predicted-distance band, or the spread's scale."""
    if variant == "global":
        return number(block["margin_m"], ".4f")
    if variant == "per_band":
        return " / ".join(number(block["band_margins_m"][name], ".3f") for name, _, _ in PRED_BANDS)
    return f"{number(block['spread_scale'], '.2f')} x spread"


def calibration_rows(records: list[dict], alpha: float) -> list[list[str]]:
    """One row of :data:`CALIBRATION_COLUMNS` per record and variant at ``alpha``, test-split
    figures: the variant val chose is marked ``*`` (the one a planner and ``SafeSDF`` take), a test
    violation rate above ``alpha`` ``!`` or ``!!`` (:func:`runtime.safe_sdf.alpha_mark`)."""
    rows = []
    for r in records:
        results = r["results"].get(f"{alpha:g}", {})
        chosen = best_variant(r["results"], alpha) if results else None
        for variant, block in results.items():
            t = block["test"]
            ci = t["violation_rate_ci95"]
            given = t["clearance_given_up_ci95"]
            rows.append([r["method"]["name"], r["dataset"]["observation"], f"{variant} *" if variant == chosen else variant,
                         margin_text(variant, block), number(t["mean_margin_m"], ".4f"),
                         " ".join(filter(None, (number(t["violation_rate"], ".2f", 100), alpha_mark(block, alpha)))),
                         "-" if ci is None else f"[{100 * ci[0]:.2f}, {100 * ci[1]:.2f}]",
                         number(t["clearance_given_up_m"], ".4f"),
                         "-" if given is None else f"[{given[0]:.4f}, {given[1]:.4f}]",
                         number(t["missed_contact_rate"], ".2f", 100)])
    return rows


CALIBRATION_MARKS = ("*: the variant val chose (a planner and SafeSDF take it); !: test violations above alpha; !!: "
                     "their whole 95 % interval above it (the margin misses alpha)")


def calibration_warnings(records: list[dict], alpha: float) -> list[str]:
    """One line per record whose val split is too thin for ``alpha`` (:func:`runtime.safe_sdf.too_few_points`)."""
    out = []
    for r in records:
        results = r["results"].get(f"{alpha:g}", {})
        if results:
            chosen = best_variant(r["results"], alpha)
            thin = thin_val_warning(results[chosen], alpha)
            out += [f"warning: {r['method']['name']} under {r['dataset']['observation']}: {thin}"] if thin else []
    return out


def calibration_table(records: list[dict], alpha: float) -> str:
    """Markdown table of :func:`calibration_rows`, its marks and :func:`calibration_warnings`."""
    lines = markdown_table(CALIBRATION_COLUMNS, calibration_rows(records, alpha)) + calibration_warnings(records, alpha)
    return "\n".join(lines) + (f"\n(alpha = {alpha:g}; margins fitted on val, figures on test within 0.25 m of the body; "
                               f"per_band margins: predicted < 1 cm / 1-5 / 5-25 / >= 25 cm; {CALIBRATION_MARKS})")
