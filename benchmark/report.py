"""Console tables of a run's results: accuracy and safety, then timing and speed-ups."""

from __future__ import annotations


def _f(value, fmt: str, scale: float = 1.0) -> str:
    return "-" if value is None else format(value * scale, fmt)


def accuracy_table(records: list[dict]) -> str:
    head = (f"{'method':<18} {'track':<6} {'MAE m':>8} {'RMSE m':>8} {'P95 m':>8} {'sign %':>7} "
            f"{'<1cm MAE':>9} {'missed %':>9} {'over p99':>9} {'cons. m':>8}")
    lines = [head, "-" * len(head)]
    for r in records:
        name = r["method"]["name"]
        if r["status"] != "ok":
            lines.append(f"{name:<18} FAILED: {r['error']}")
            continue
        m, s = r["metrics"]["overall"], r["metrics"]["safety"]
        lines.append(f"{name:<18} {r['method']['track']:<6} {_f(m['mae'], '8.4f')} {_f(m['rmse'], '8.4f')} "
                     f"{_f(m['p95'], '8.4f')} {_f(m['sign_accuracy'], '7.2f', 100)} "
                     f"{_f(r['metrics']['per_band']['lt_1cm']['mae'], '9.4f')} "
                     f"{_f(s['missed_contact_rate'], '9.2f', 100)} {_f(s['overestimate_p99'], '9.4f')} "
                     f"{_f(s['conservativeness'], '8.4f')}")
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
        lines.append(f"{r['method']['name']:<18} {t['prepare']['median_ms']:>11.2f} "
                     + " ".join(f"{t['query'][s]['median_ms']:>11.2f}" for s in sizes) + " "
                     + " ".join(f"{_f(speed.get(s), '9.1f')}" for s in sizes)
                     + f"   {t['prepare']['runs']}/{runs} ({t['clock']}, {t['device']})")
    return "\n".join(lines) + "\n(x N: median query time of trimesh-gt / the method's, same run)"
