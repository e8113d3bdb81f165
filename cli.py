"""HumanSDF Bench: the one entry point. ``python cli.py COMMAND --help`` for each command.

Thin by design: parse arguments, call one library function, print. Mistakes a user can fix
exit with code 2 and one line on stderr; no traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from generators.errors import UserError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise UserError(f"{self.prog}: {message} (see --help)")


def _ratios(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected TRAIN/VAL/TEST like 0.9/0.05/0.05, got {text!r}") from None
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers TRAIN/VAL/TEST, got {text!r}")
    return parts


def _env(name: str, wanted: bool) -> str | None:
    """An environment variable's value, only where the command needs it."""
    return os.environ.get(name) if wanted else None


def cmd_generate(args) -> int:
    from generators.pipeline import generate
    from generators.plan import AMASS_DATASETS, MOCAP_DATASETS, GenerateConfig, default_frames, default_split

    d = GenerateConfig()

    from generators.executors import Executor

    executor = Executor("dask" if args.scheduler else args.executor, args.workers, args.scheduler)
    frames = default_frames(args.dataset)
    if args.frames_per_sequence or args.total_frames:
        frames = {"frames_per_sequence": args.frames_per_sequence or d.frames_per_sequence, "total_frames": args.total_frames}
    config = GenerateConfig(dataset=args.dataset, body=args.body, sequences=args.sequences, **frames,
                            queries=args.queries, seed=args.seed,
                            split_ratios=args.split_ratios or default_split(args.dataset), split_by=args.split_by,
                            train_vertices=args.train_vertices, observations=args.observations,
                            shard_size=args.shard_size,
                            mocap_dir=args.mocap_dir or _env("HSDF_MOCAP_DIR", args.dataset in MOCAP_DATASETS),
                            amass_dir=args.amass_dir or _env("HSDF_AMASS_DIR", args.dataset in AMASS_DATASETS),
                            smplh_dir=args.smplh_dir or _env("HSDF_SMPLH_DIR", args.body == "smplh"))
    report = generate(config, args.out, progress=not args.quiet, executor=executor)
    rate = report.samples / report.seconds if report.built_shards else float("nan")
    print(f"{report.samples} samples, {report.built_shards} shards built in {report.seconds:.1f} s"
          + (f" ({rate:.2f} samples/s)" if report.built_shards else " (nothing left to build)"), file=sys.stderr)
    print(report.path)
    return 0


def _dataset_arg(args) -> Path:
    """The dataset of ``validate`` and ``show``: ``--data DIR`` as in every other command, or
    (the old spelling, kept for one release) the directory as the positional argument."""
    if args.path and args.data and Path(args.path) != Path(args.data):
        raise UserError(f"two datasets given ({args.path} and --data {args.data}); give one, with --data")
    if not (args.path or args.data):
        raise UserError("give the dataset directory with --data DIR/<dataset>/<version>")
    return Path(args.data or args.path)


def cmd_doctor(args) -> int:
    from generators.doctor import report, run_checks

    checks = run_checks()
    print(report(checks))
    return 1 if any(c.required and not c.ok for c in checks) else 0


def cmd_validate(args) -> int:
    from generators.validate import dataset_leakage, validate_dataset

    root = _dataset_arg(args)
    problems = validate_dataset(root)
    for p in problems:
        print(p)
    if not problems:
        print(dataset_leakage(root).summary(), file=sys.stderr)
    print(f"{root}: {'valid' if not problems else f'{len(problems)} problem(s)'}", file=sys.stderr)
    return 1 if problems else 0


def cmd_show(args) -> int:
    from generators.dataset import open_dataset
    from generators.render import default_samples, render_samples

    method = None
    if args.method:
        from baselines.registry import make_method

        method = make_method(args.method, _params(args.param or [], [args.method]).get(args.method))
    if not 0.0005 <= args.spacing <= 0.05:
        raise UserError(f"--spacing {args.spacing}: give the slice grid spacing in metres, 0.0005 to 0.05")
    dataset = open_dataset(_dataset_arg(args), validate=False)
    ids = args.sample or default_samples(dataset)
    print(render_samples(dataset, ids, Path(args.out), args.observation, method, args.method, args.spacing))
    return 0


def _sizes(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(",") if s)
    except ValueError:
        raise UserError(f"--sizes {text!r}: expected query counts like 1000,20000") from None


def _write_bench(out: str | None, payload: dict) -> None:
    if out:
        from generators.writer import write_json

        Path(out).parent.mkdir(parents=True, exist_ok=True)
        write_json(Path(out), payload)
        print(f"wrote {out}", file=sys.stderr)


def cmd_show_motion(args) -> int:
    import numpy as np

    from generators.bodies import load_body_model
    from generators.motion.asf_amc import read_amc, read_asf
    from generators.motion.bvh import read_bvh
    from generators.motion.mocap import clip_ids, source_joint_positions, to_motion
    from generators.render import render_retarget
    from generators.shard_builder import place_on_floor

    path = Path(args.file)
    if path.suffix.lower() == ".bvh":
        clip = read_bvh(path, drop_first=not args.keep_first)
    elif path.suffix.lower() == ".amc":
        if not args.skeleton:
            raise UserError(f"{path} is an AMC motion: pass its ASF skeleton with --skeleton FILE")
        clip = read_amc(path, read_asf(Path(args.skeleton)), fps=args.fps)
    else:
        raise UserError(f"{path}: expected a .bvh or .amc file")
    frames = [int(f) for f in args.frame_indices.split(",")] if args.frame_indices else \
        list(np.linspace(0, clip.num_frames - 1, 3).astype(int))
    bad = [f for f in frames if not 0 <= f < clip.num_frames]
    if bad:
        raise UserError(f"--frame-indices {bad}: {path} has frames 0..{clip.num_frames - 1}")
    sequence, subject, label = clip_ids(path)
    motion = to_motion(clip, sequence, subject, "show", label).select(np.array(frames))
    body = load_body_model(args.body)
    rng = np.random.default_rng(0)
    batch = body.pose(motion.poses, motion.trans, np.stack([body.subject_shape(rng)] * len(frames)))
    vertices, keypoints = place_on_floor(batch.vertices, batch.keypoints)   # as in the datasets
    print(render_retarget(source_joint_positions(clip)[frames], vertices, keypoints, frames, path.name, Path(args.out)))
    return 0


def cmd_bench(args) -> int:
    sizes = _sizes(args.sizes)
    if args.name == "gt":
        from benchmark.gt_bench import rows_as_dicts, run_gt_bench

        print(f"{'queries':>7} {'ours_ms':>10} {'trimesh_ms':>12} {'speedup':>10} {'max|Δd| m':>12} {'sign':>8}")
        rows = run_gt_bench(sizes, seed=args.seed)
        _write_bench(args.out, {"bench": "gt", "rows": rows_as_dicts(rows)})
        return 0
    if args.name == "posefilm":
        from dataclasses import asdict

        from baselines.posefilm.method import SHIPPED
        from benchmark.frames import load_eval_set
        from benchmark.posefilm_bench import rows_as_dicts, run_path_bench, run_stage_bench
        from benchmark.records import environment

        if not args.data:
            raise UserError("bench posefilm needs --data DIR/<dataset>/<version> (its test frame 0 is timed)")
        data = load_eval_set(Path(args.data), frames=1, seed=args.seed)
        checkpoint = args.checkpoint or SHIPPED
        rows = run_stage_bench(data, checkpoint, sizes, args.precision, args.device, seed=args.seed)
        print(f"{'stage':<28} {'per':<14} {'median ms':>10} {'p90 ms':>9}")
        for r in rows:
            print(f"{r.stage:<28} {r.per:<14} {r.median_ms:>10.3f} {r.p90_ms:>9.3f}")
        paths = run_path_bench(data, checkpoint, sizes, args.device, seed=args.seed)
        print(f"\n{'path':<14} {'prepare ms':>10} " + " ".join(f"{'q' + str(n) + ' ms':>10}" for n in sizes)
              + " " + " ".join(f"{'x' + str(n):>7}" for n in sizes) + f" {'max |d| m':>10} {'mean |d| m':>10} {'first s':>8}")
        for p in paths:
            print(f"{p.path:<14} {p.prepare_ms:>10.3f} " + " ".join(f"{p.query_ms[str(n)]:>10.3f}" for n in sizes) + " "
                  + " ".join(f"{p.speedup[str(n)]:>7.2f}" for n in sizes)
                  + f" {p.max_deviation_m:>10.5f} {p.mean_deviation_m:>10.6f} {p.first_call_s:>8.1f}")
        print("(x N: eager fp32's prepare + query time over the path's; |d|: deviation from eager fp32 on the frame's "
              "queries)")
        _write_bench(args.out, {"bench": "posefilm", "checkpoint": checkpoint, "precision": args.precision,
                                "dataset": {k: data.dataset[k] for k in ("name", "version", "content_hash")},
                                "frame": data.sample_ids[0], "stages": rows_as_dicts(rows),
                                "paths": [asdict(p) for p in paths], "environment": environment()})
        return 0
    if args.name == "generate":
        from benchmark.generate_bench import STAGES, run_generate_bench
        from benchmark.records import environment
        from generators.plan import GenerateConfig

        config = GenerateConfig(sequences=args.sequences, frames_per_sequence=args.frames_per_sequence, seed=args.seed)
        result = run_generate_bench(config, workers=args.workers, dask=not args.no_dask)
        print(f"{'executor':<34} {'samples':>7} {'wall s':>7} {'samples/s':>9} {'core s/sample':>13}  "
              + " ".join(f"{k + ' ms':>16}" for k in STAGES))
        for r in result["runs"]:
            ms = r["stage_ms_per_sample"]
            print(f"{r['executor']:<34} {r['samples']:>7} {r['wall_s']:>7.1f} {r['samples_per_s']:>9.2f} "
                  f"{r['core_s_per_sample']:>13.3f}  " + " ".join(f"{ms[k]:>16.1f}" for k in ms))
        gt = result["runs"][0]["gt_order"]
        print(f"ground truth, {gt['queries']} queries: {gt['given_order_ms']:.1f} ms in the given order, "
              f"{gt['z_order_ms']:.1f} ms in Z order ({gt['speedup']:.2f}x, identical values)")
        obs = result["observations"]
        print(f"observation profiles {','.join(obs['profiles'])}: {obs['samples_per_s']:.2f} samples/s against "
              f"{obs['ideal_only_samples_per_s']:.2f} with ideal alone ({obs['rate_ratio']:.2f}x the rate, {obs['executor']})")
        cmu = result["cmu_protocol"]
        print(f"full CMU protocol ({cmu['samples']:,} samples): {cmu['core_hours']:.1f} core-hours; "
              + ", ".join(f"{h:.2f} h on {n} cores" for n, h in cmu["hours_on"].items()))
        _write_bench(args.out, {"bench": "generate", **result, "environment": environment()})
        return 0
    if args.name == "sensors":
        from benchmark.records import environment
        from benchmark.sensor_bench import print_sensor_bench, run_sensor_bench

        result = run_sensor_bench(seed=args.seed)
        print_sensor_bench(result)
        _write_bench(args.out, {"bench": "sensors", **result, "environment": environment()})
        return 0
    if args.name == "skelshell":
        from benchmark.frames import load_eval_set
        from benchmark.posefilm_bench import rows_as_dicts
        from benchmark.records import environment
        from benchmark.skelshell_bench import run_skelshell_bench

        if not args.data:
            raise UserError("bench skelshell needs --data DIR/<dataset>/<version> (its test frame 0 is timed)")
        data = load_eval_set(Path(args.data), frames=1, queries=1, seed=args.seed, observation=args.observation)
        checkpoint = args.checkpoint or "skelshell-ideal.pt"
        rows = run_skelshell_bench(data, checkpoint, sizes, seed=args.seed)
        print(f"{'stage':<28} {'per':<16} {'median ms':>10} {'p90 ms':>9}")
        for r in rows:
            print(f"{r.stage:<28} {r.per:<16} {r.median_ms:>10.3f} {r.p90_ms:>9.3f}")
        _write_bench(args.out, {"bench": "skelshell", "checkpoint": checkpoint, "observation": args.observation,
                                "dataset": {k: data.dataset[k] for k in ("name", "version", "content_hash")},
                                "frame": data.sample_ids[0], "stages": rows_as_dicts(rows), "environment": environment()})
        return 0
    raise UserError(f"unknown benchmark {args.name!r}; available: gt, posefilm, skelshell, generate, sensors")


def _params(pairs: list[str], names: list[str]) -> dict[str, dict[str, str]]:
    """``--param key=value`` (one method) or ``--param METHOD.key=value`` into {method: {key: value}}."""
    out: dict[str, dict[str, str]] = {}
    for pair in pairs:
        key, eq, value = pair.partition("=")
        if not eq or not key:
            raise UserError(f"--param {pair!r}: expected key=value or METHOD.key=value")
        method, dot, key = key.rpartition(".") if "." in key else ("", "", key)
        if not method:
            if len(names) != 1:
                raise UserError(f"--param {pair!r}: with several methods, write METHOD.{key}={value}")
            method = names[0]
        if method not in names:
            raise UserError(f"--param {pair!r}: {method!r} is not among the methods evaluated ({', '.join(names)})")
        out.setdefault(method, {})[key] = value
    return out


def _method_names(text: str) -> list[str]:
    """``--method``: names, comma-separated, where ``all`` stands for every registered method and
    ``sensor`` for every sensor-track one (each name once, in the order given)."""
    from baselines.registry import available, make_method

    names: list[str] = []
    for item in (n for n in text.split(",") if n):
        if item in ("all", "sensor"):
            names += [n for n in available() if item == "all" or make_method(n).track == "sensor"]
        else:
            names.append(item)
    if not names:
        raise UserError("--method is empty; give a name, a comma list, 'all' or 'sensor'")
    return list(dict.fromkeys(names))


def cmd_evaluate(args) -> int:
    from benchmark.evaluate import EvalConfig, evaluate_methods
    from benchmark.frames import load_eval_set
    from benchmark.records import write_result
    from benchmark.report import accuracy_table, timing_table

    names = _method_names(args.method)
    params = _params(args.param or [], names)
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise UserError("--device cuda: no CUDA GPU is visible to torch (torch.cuda.is_available() is False); "
                            "use --device cpu")
    out = Path(args.out)
    several = len(names) > 1
    if not several:  # one method: a bad name or parameter is the user's error, found before any data is read
        from baselines.registry import make_method

        make_method(names[0], params.get(names[0]), args.device)
    if several and out.suffix == ".json":
        raise UserError(f"--out {out}: with several methods --out is a directory (DIR/<method>.json is written)")
    sizes = _sizes(args.sizes)
    config = EvalConfig(seed=args.seed, device=args.device, sizes=sizes, warmup=args.warmup, runs=args.runs,
                        budget_s=args.time_budget or None, timing=not args.no_timing and bool(sizes))
    data = load_eval_set(Path(args.data), split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))

    def path_of(name: str) -> Path:
        return out / f"{name.replace(':', '_').replace('/', '_')}.json" if several else out

    def save(result) -> None:  # as each method finishes, so an interrupted run keeps what is done
        write_result(path_of(result.name), result.record, result.predictions, data)

    results = evaluate_methods(names, data, config, params, log=log, on_result=save)
    for r in results:
        if r.record["speedup"]:
            save(r)  # now with the speed-up over trimesh-gt measured in this run
        if log:
            log(f"wrote {path_of(r.name)}")
    records = [r.record for r in results]
    print(f"{data.dataset['name']} {data.dataset['version']} {data.dataset['split']}, observed by "
          f"{data.dataset['observation']}: {len(data.sample_ids)} frames x {data.sdf.shape[1]} queries, seed {args.seed}")
    print(accuracy_table(records))
    if config.timing:
        print()
        print(timing_table(records))
    return 0 if all(r.ok for r in results) else 1


ORACLE_EXACT = ("exact-gt", "trimesh-gt")     # exact fields: no error to calibrate, a zero margin


def cmd_plan(args) -> int:
    from benchmark.planning.execute import PlanningConfig
    from benchmark.planning.run import planning_table, run_planning, write_record

    names = _method_names(args.method)
    if args.scenes < 1:
        raise UserError(f"--scenes {args.scenes}: give at least 1")
    margins = {}
    if args.margin == "calibrated":
        from benchmark.planning.margins import calibrated_margin

        if not args.calibration:
            raise UserError("--margin calibrated needs --calibration DIR, the calibration records of the methods "
                            "(python cli.py calibrate --out DIR)")
        margins = {n: calibrated_margin(n, Path(args.calibration), args.observation, args.alpha, args.margin_variant)
                   for n in names if n not in ORACLE_EXACT}
        fixed = 0.0
    else:
        try:
            fixed = float(args.margin)
        except ValueError:
            raise UserError(f"--margin {args.margin!r}: give metres (0.03) or 'calibrated'") from None
    config = PlanningConfig(planner=args.planner, margin=fixed)
    drawn = {}

    def keep(scene, method, outcome):
        if args.render and scene.index == args.render_scene:
            drawn[method] = (scene, outcome)

    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    people = None
    if args.data:
        from benchmark.planning.scene import DatasetPeople

        people = DatasetPeople(Path(args.data), args.split)
    record = run_planning(names, args.scenes, args.seed, config, _params(args.param or [], names), log, keep, people,
                          args.observation, margins)
    write_record(Path(args.out), record)
    print(planning_table(record))
    print(f"wrote {args.out}")
    if args.render:
        from benchmark.planning.render import render_runs

        if not drawn:
            raise UserError(f"--render-scene {args.render_scene} is not among the {args.scenes} scenes run")
        scene = next(iter(drawn.values()))[0]
        print(f"picture: {render_runs(scene, {m: o for m, (_, o) in drawn.items()}, Path(args.render))}")
    return 0


def cmd_calibrate(args) -> int:
    from benchmark.calibration_record import CalibrationProtocol, load_splits, run_calibration, write_calibration
    from benchmark.report import calibration_table

    names = _method_names(args.method)
    params = _params(args.param or [], names)
    if not 0 < args.alpha < 1:
        raise UserError(f"--alpha {args.alpha}: give a rate between 0 and 1, e.g. 0.01")
    out = Path(args.out)
    if len(names) > 1 and out.suffix == ".json":
        raise UserError(f"--out {out}: with several methods --out is a directory (DIR/<method>.json is written)")
    protocol = CalibrationProtocol(args.calibration_frames, args.frames, args.queries, args.seed,
                                   tuple(sorted({args.alpha, 0.01, 0.001}, reverse=True)))
    val, test = load_splits(Path(args.data), args.observation, protocol)
    records = []
    for name in names:
        if not args.quiet:
            print(f"{name}: {len(val.sample_ids)} val + {len(test.sample_ids)} test frames x {protocol.queries} "
                  f"queries, observed by {args.observation}", file=sys.stderr)
        record, predictions = run_calibration(name, val, test, protocol, params.get(name), progress=not args.quiet)
        path = out if out.suffix == ".json" else out / f"{name.replace(':', '_').replace('/', '_')}.json"
        records.append(write_calibration(path, record, predictions, val, test))
        if not args.quiet:
            print(f"wrote {path}", file=sys.stderr)
    print(calibration_table(records, args.alpha))
    return 0


def cmd_gradients(args) -> int:
    from benchmark.frames import load_eval_set
    from benchmark.gradients import GradientConfig, gradient_table, run_gradients, write_gradients

    names = _method_names(args.method)
    params = _params(args.param or [], names)
    data = load_eval_set(Path(args.data), split=args.split, frames=args.frames, queries=args.queries, seed=args.seed,
                         observation=args.observation)
    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    record = run_gradients(names, data, GradientConfig(seed=args.seed, runs=args.runs), params, log)
    write_gradients(Path(args.out), record)
    print(gradient_table(record))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0 if all(e["status"] == "ok" for e in record["methods"].values()) else 1


def cmd_verify(args) -> int:
    from leaderboard.verify import verify_record

    failed = 0
    for path in args.records:
        checked = verify_record(Path(path), Path(args.data))
        if checked.ok:
            print(f"{path}: verified (every metric recomputed from its predictions and {args.data})")
        else:
            failed += 1
            print(f"{path}: does not verify", file=sys.stderr)
            for problem in checked.problems:
                print(f"  {problem}", file=sys.stderr)
    return 1 if failed else 0


def cmd_leaderboard(args) -> int:
    from leaderboard.build import build_leaderboard

    built = build_leaderboard(Path(args.results), [Path(d) for d in args.data], Path(args.out),
                              Path(args.markdown) if args.markdown else None,
                              log=lambda msg: print(msg, file=sys.stderr))
    print(f"{len(built.rendered)} records rendered, {len(built.skipped)} skipped", file=sys.stderr)
    print(built.markdown)
    print(built.page)
    return 1 if built.skipped else 0


def _read_config(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"config file {path} does not exist") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"config file {path} is not valid JSON: {exc}") from None


def cmd_train(args) -> int:
    from baselines.posefilm.train import TrainConfig, train

    raw = _read_config(Path(args.config)) if args.config else {}
    if isinstance(raw, dict) and raw.get("method") == "skelshell":
        return _train_skelshell(args, raw)
    config = TrainConfig.from_dict(raw)
    record = train(Path(args.data), Path(args.out), config, resume=args.resume, progress=not args.quiet,
                   log=lambda msg: print(msg, file=sys.stderr))
    if os.environ.get("RANK", "0") != "0":        # under torchrun, rank 0 reports
        return 0
    best = record["best"] or {}
    print(f"{record['epochs']} epochs, {record['steps']} steps in {record['seconds'] / 60:.1f} min; best epoch "
          f"{best.get('epoch')}: val MAE {best.get('val_mae', float('nan')):.4f} m, sign "
          f"{100 * best.get('val_sign_accuracy', float('nan')):.1f}%", file=sys.stderr)
    print(Path(args.out) / "best.pt")
    return 0


def _train_skelshell(args, raw: dict) -> int:
    from baselines.skelshell.train import SkelShellConfig, train

    record = train(Path(args.data), Path(args.out), SkelShellConfig.from_dict(raw), resume=args.resume,
                   log=lambda msg: None if args.quiet else print(msg, file=sys.stderr))
    best = record["best"] or {}
    print(f"{record['epochs']} epochs, {record['steps']} steps in {record['seconds'] / 60:.1f} min; best epoch "
          f"{best.get('epoch')}: val MAE {best.get('val_mae', float('nan')):.4f} m, sign "
          f"{100 * best.get('val_sign_accuracy', float('nan')):.1f}%, missed contacts "
          f"{100 * best.get('val_missed_contact_rate', float('nan')):.1f}%", file=sys.stderr)
    print(Path(args.out) / "best.pt")
    return 0


def cmd_curves(args) -> int:
    from leaderboard.curves import extrapolate, plot_curves, read_curve

    curves = []
    for item in args.training:
        path, _, label = item.partition("=")
        try:
            curves.append(read_curve(Path(path), label or None))
        except FileNotFoundError:
            raise UserError(f"{path} does not exist (python cli.py train writes RUN_DIR/training.json)") from None
        except (ValueError, KeyError, json.JSONDecodeError) as exc:
            raise UserError(f"{path} is not a training record: {exc}") from None
    fits = {c.label: extrapolate(c) for c in curves}
    for label, fit in fits.items():
        reach = (fit["queries"] or {}).get("at_target")
        print(f"{label}: final val MAE {fit['final_val_mae']:.4f} m; "
              + (f"the power-law fit reaches {fit['target_mae']} m at {reach:.3g} queries seen" if reach else
                 "the fit does not reach the target"), file=sys.stderr)
    if args.json:
        _write_bench(args.json, fits)
    print(plot_curves(curves, Path(args.out)))
    return 0


def cmd_export(args) -> int:
    from baselines.posefilm.export import export_model, export_weights
    from baselines.posefilm.method import resolve_checkpoint

    checkpoint = resolve_checkpoint(args.checkpoint)
    suffix = {"onnx": ".onnx", "torchscript": ".ts", "weights": ".fp16.pt"}[args.format]
    out = Path(args.out) if args.out else checkpoint.with_suffix(suffix)
    if args.format == "weights":
        record = checkpoint.parent / "training.json"
        print(export_weights(checkpoint, out, json.loads(record.read_text()) if record.exists() else None))
    else:
        print(export_model(checkpoint, args.format, out))
    return 0


def _method_options(parser: argparse.ArgumentParser) -> None:
    """``--param`` and ``--quiet``, as every command that runs methods takes them."""
    parser.add_argument("--param", action="append", metavar="KEY=VALUE",
                        help="method parameter (repeatable); METHOD.KEY=VALUE with several methods")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def _frame_options(parser: argparse.ArgumentParser, frames: int, what: str) -> None:
    """``--frames``, ``--queries`` and ``--seed``: which frames and queries a command runs on."""
    parser.add_argument("--frames", type=int, default=frames, help=f"{what} (default {frames})")
    parser.add_argument("--queries", type=int, default=1000, help="queries per frame, subsampled per stratum (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="chooses the frames and queries (default 0)")


def build_parser() -> argparse.ArgumentParser:
    from baselines.registry import BUILTIN
    from generators.bodies import BODY_MODELS
    from generators.sensors.profiles import PROFILES
    from generators.plan import DATASETS, GenerateConfig

    d = GenerateConfig()
    p = _Parser(prog="cli.py", description="HumanSDF Bench: human-body signed distance fields for HRC.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("generate", help="generate a dataset (resumable; same bytes for any --workers)")
    g.add_argument("--dataset", default=d.dataset, help=f"one of: {', '.join(DATASETS)}")
    g.add_argument("--body", default=d.body, help=f"body model, one of: {', '.join(BODY_MODELS)}")
    g.add_argument("--out", default="data", help="output root; the dataset goes to OUT/<dataset>/<version>")
    g.add_argument("--sequences", type=int, default=d.sequences,
                   help="motion sequences (mocap datasets: at most this many takes, the first by path)")
    g.add_argument("--mocap-dir", help="cmu-mocap, hdm05-mocap: your motion-capture files (default $HSDF_MOCAP_DIR)")
    g.add_argument("--amass-dir", help="cmu, grab, humaneva, hdm05: your AMASS download (default $HSDF_AMASS_DIR)")
    g.add_argument("--smplh-dir", help="--body smplh: your SMPL-H model files (default $HSDF_SMPLH_DIR)")
    g.add_argument("--frames-per-sequence", type=int, default=None,
                   help="frames taken per sequence (default 4; cmu, cmu-mocap 10)")
    g.add_argument("--total-frames", type=int, default=None,
                   help="frames over the whole set, spread evenly over its sequences (default for grab, humaneva, "
                        "hdm05, hdm05-mocap: 2000, as in the paper)")
    g.add_argument("--queries", type=int, default=d.queries, help="query points per sample (Q)")
    g.add_argument("--seed", type=int, default=d.seed)
    g.add_argument("--split-ratios", "--split", dest="split_ratios", type=_ratios, default=None, metavar="TRAIN/VAL/TEST",
                   help="split ratios over the --split-by units (default 0.9/0.05/0.05; grab, humaneva, hdm05, "
                        "hdm05-mocap: 0/0/1); the old spelling --split stays for one release")
    g.add_argument("--split-by", choices=("sequence", "subject"), default=None,
                   help="what a split keeps whole (default: subject for synthetic, sequence for recorded motion, "
                        "the paper's CMU protocol)")
    g.add_argument("--train-vertices", action="store_true", help="store mesh vertices in train shards too")
    g.add_argument("--observations", default=",".join(PROFILES),
                   help=f"observation profiles written into every split, comma-separated (default: all: "
                        f"{','.join(PROFILES)}; ideal is always written)")
    g.add_argument("--shard-size", type=int, default=d.shard_size, help="samples per shard (default 50, as the paper)")
    g.add_argument("--workers", type=int, default=1, help="worker processes (local, or the LocalCluster's)")
    g.add_argument("--executor", default="local", choices=("local", "dask"),
                   help="local processes, or Dask (a LocalCluster of --workers unless --scheduler is given)")
    g.add_argument("--scheduler", help="a running Dask scheduler, e.g. tcp://HOST:8786 (implies --executor dask); "
                                       "its workers must see --out at the same path")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=cmd_generate, on_interrupt="finished shards are kept; rerun the same command to resume")

    dr = sub.add_parser("doctor", help="check the install: required and optional packages, the Anny cache, a GPU, "
                                       "your licensed files; says what each missing piece would enable")
    dr.set_defaults(func=cmd_doctor)

    v = sub.add_parser("validate", help="check schema, hashes, leakage, shapes, dtypes, NaNs (exit 1 on problems)")
    v.add_argument("path", nargs="?", help=argparse.SUPPRESS)
    v.add_argument("--data", help="dataset directory DIR/<dataset>/<version> (a bare DIR also works, for one release)")
    v.set_defaults(func=cmd_validate)

    s = sub.add_parser("show", help="draw samples: the shaded body from the front and the side beside SDF slices "
                                    "through the pelvis; with --method, its prediction and error slices")
    s.add_argument("path", nargs="?", help=argparse.SUPPRESS)
    s.add_argument("--data", help="dataset directory DIR/<dataset>/<version> (a bare DIR also works, for one release)")
    s.add_argument("--sample", action="append", help="sample id (repeatable; default: 3 test samples)")
    s.add_argument("--observation", help="the profile whose estimated keypoints and observed points are overlaid, and "
                                         "which a --method sees (default tof-2, or the first stored)")
    s.add_argument("--method", help="a registered method: draw its prediction and error beside the ground truth")
    s.add_argument("--param", action="append", metavar="KEY=VALUE", help="method parameter (repeatable)")
    s.add_argument("--spacing", type=float, default=0.0025, help="slice grid spacing in metres (default 0.0025)")
    s.add_argument("--out", required=True, help="PNG file to write")
    s.set_defaults(func=cmd_show)

    m = sub.add_parser("show-motion", help="draw mocap frames: the source skeleton beside the retargeted body")
    m.add_argument("file", help="a .bvh file, or an .amc file with --skeleton")
    m.add_argument("--skeleton", help="the ASF skeleton of an AMC file")
    m.add_argument("--frame-indices", "--frames", dest="frame_indices",
                   help="comma-separated frame indices (default: first, middle, last); --frames, elsewhere a count, "
                        "stays an alias here for one release")
    m.add_argument("--fps", type=float, default=120.0, help="AMC frame rate (not stored in the file; CMU, HDM05: 120)")
    m.add_argument("--keep-first", action="store_true", help="BVH: keep frame 0 (CMU's conversions start with a T-pose)")
    m.add_argument("--body", default="anny")
    m.add_argument("--out", required=True, help="PNG file to write")
    m.set_defaults(func=cmd_show_motion)

    b = sub.add_parser("bench", help="benchmarks that print side-by-side ratios")
    b.add_argument("name", help="gt: our ground truth vs trimesh; posefilm: PoseFiLM's time per stage; skelshell: "
                                "SkelShell's time per stage; "
                                "generate: generation throughput per executor and stage; sensors: the sensor model against its "
                                "specification")
    b.add_argument("--sizes", default="1000,5000,20000,50000", help="query counts, comma-separated")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--data", help="posefilm, skelshell: dataset directory DIR/<dataset>/<version>")
    b.add_argument("--checkpoint", help="posefilm, skelshell: checkpoint path or shipped name (default: the shipped one)")
    b.add_argument("--observation", default="ideal", help="skelshell: the observation profile of the timed frame")
    b.add_argument("--precision", default="fp32", choices=("fp32", "bf16"), help="posefilm: autocast precision")
    b.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    b.add_argument("--sequences", type=int, default=20, help="generate: procedural sequences (x2 frames x5 shapes)")
    b.add_argument("--frames-per-sequence", type=int, default=2, help="generate: frames per sequence")
    b.add_argument("--workers", type=int, default=2, help="generate: workers of the parallel runs")
    b.add_argument("--no-dask", action="store_true", help="generate: leave out the Dask LocalCluster run")
    b.add_argument("--out", help="write the rows as JSON here")
    b.set_defaults(func=cmd_bench)
    pl = sub.add_parser("plan", help="IRB120 motion planning around a moving person through SDF methods (OMPL)")
    pl.add_argument("--method", default="exact-gt,posefilm,capsules19,nearest-point,aabb",
                    help="a method name, a comma list, or 'all' (every registered method, as in evaluate); "
                         "default: exact-gt,posefilm,capsules19,nearest-point,aabb")
    pl.add_argument("--scenes", type=int, default=50, help="seeded scenes (default 50)")
    pl.add_argument("--seed", type=int, default=0, help="scene family (default 0)")
    pl.add_argument("--data", help="take the person from this dataset's sequences (DIR/<dataset>/<version>); "
                                   "default: the procedural forward arm raise")
    pl.add_argument("--split", default="test", help="with --data: the split (one that stores meshes; default test)")
    pl.add_argument("--planner", default="rrtconnect", choices=("rrtconnect", "rrt"))
    pl.add_argument("--margin", default="0.03",
                    help="safety margin in metres (default 0.03), or 'calibrated': each method's margin from its "
                         "calibration record in --calibration (exact-gt and trimesh-gt keep 0)")
    pl.add_argument("--calibration", help="with --margin calibrated: the folder of calibration records "
                                          "(python cli.py calibrate --out DIR)")
    pl.add_argument("--alpha", type=float, default=0.01, help="with --margin calibrated: the violation rate (default 0.01)")
    pl.add_argument("--margin-variant", default="best", choices=("best", "global", "per_band", "normalised"),
                    help="with --margin calibrated: which margin (default best: the least clearance given up on val)")
    pl.add_argument("--observation", default="ideal",
                    help=f"how the robot sees the person, one of: {', '.join(PROFILES)} (default ideal)")
    pl.add_argument("--out", required=True, help="RESULT.json (schemas/planning_result.schema.json)")
    pl.add_argument("--render", help="the executed paths of one scene: FILE.png (a strip per method) or FILE.gif "
                                     "(an animation)")
    pl.add_argument("--render-scene", type=int, default=0, help="the scene --render draws (default 0)")
    _method_options(pl)
    pl.set_defaults(func=cmd_plan)

    cb = sub.add_parser("calibrate", help="safety margins by split-conformal calibration on val, checked on test")
    cb.add_argument("--method", required=True, help="a method name, a comma list, 'all', or 'sensor' (every "
                                                    "sensor-track method)")
    cb.add_argument("--data", required=True, help="dataset directory DIR/<dataset>/<version> (its val and test splits)")
    cb.add_argument("--observation", default="ideal", help=f"observation profile, one of: {', '.join(PROFILES)}")
    cb.add_argument("--alpha", type=float, default=0.01,
                    help="the violation rate printed (default 0.01; the record always holds 0.01 and 0.001 too)")
    cb.add_argument("--calibration-frames", type=int, default=200, help="val frames chosen by seed (default 200)")
    _frame_options(cb, 100, "test frames chosen by seed, as evaluate")
    cb.add_argument("--out", required=True, help="F.json for one method, or a directory (DIR/<method>.json)")
    _method_options(cb)
    cb.set_defaults(func=cmd_calibrate, on_interrupt="the records of the methods that finished are kept")

    gr = sub.add_parser("gradients", help="gradient accuracy (angle to the exact gradient) and cost, per method")
    gr.add_argument("--method", required=True, help="a method name, a comma list, 'all', or 'sensor'")
    gr.add_argument("--data", required=True, help="dataset directory DIR/<dataset>/<version>")
    gr.add_argument("--split", default="test", help="a split that stores meshes (default test)")
    gr.add_argument("--observation", default="ideal", help=f"observation profile, one of: {', '.join(PROFILES)}")
    _frame_options(gr, 30, "frames chosen by seed")
    gr.add_argument("--runs", type=int, default=30, help="timed calls of query and of gradient (default 30)")
    gr.add_argument("--out", required=True, help="RESULT.json (schemas/gradient_result.schema.json)")
    _method_options(gr)
    gr.set_defaults(func=cmd_gradients)

    r = sub.add_parser("verify", help="recompute a result record's metrics from its predictions and dataset (exit 1 on a difference)")
    r.add_argument("records", nargs="+", help="result record JSON files")
    r.add_argument("--data", required=True, help="the dataset directory DIR/<dataset>/<version> they were measured on")
    r.set_defaults(func=cmd_verify)

    lb = sub.add_parser("leaderboard", help="verify every record and render LEADERBOARD.md and an offline HTML page")
    lb.add_argument("--results", default="leaderboard/results", help="folder of result records (searched recursively)")
    lb.add_argument("--data", nargs="+", default=[], help="dataset directories the records were measured on")
    lb.add_argument("--out", default="leaderboard/site", help="folder for index.html and its plots")
    lb.add_argument("--markdown", help="where LEADERBOARD.md goes (default OUT/LEADERBOARD.md)")
    lb.set_defaults(func=cmd_leaderboard)

    t = sub.add_parser("train", help="train PoseFiLM or SkelShell (\"method\": \"skelshell\" in the config; resumable: "
                                     "best.pt, last.pt, log.csv, training.json)")
    t.add_argument("--data", required=True, help="dataset directory DIR/<dataset>/<version> (train and val splits)")
    t.add_argument("--config", help="JSON training config (configs/*.json); default: the paper's settings")
    t.add_argument("--out", required=True, help="run directory")
    t.add_argument("--resume", action="store_true", help="continue the run in --out after its last epoch")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train, on_interrupt="RUN_DIR/last.pt holds the last finished epoch; rerun with --resume")

    c = sub.add_parser("curves", help="learning curves: validation MAE against training compute, from training.json records")
    c.add_argument("--training", nargs="+", required=True, help="training.json files, each optionally =LABEL")
    c.add_argument("--out", required=True, help="PNG to write")
    c.add_argument("--json", help="also write the power-law fits (where each curve would reach the paper's MAE)")
    c.set_defaults(func=cmd_curves)

    x = sub.add_parser("export", help="export a PoseFiLM checkpoint: fp16 weights to ship, TorchScript or ONNX")
    x.add_argument("--checkpoint", required=True, help="a checkpoint path (RUN_DIR/best.pt) or a shipped name")
    x.add_argument("--format", required=True, choices=("weights", "torchscript", "onnx"),
                   help="weights: small fp16 checkpoint (+ training summary); torchscript/onnx: one-call model "
                        "(keypoints, surface, queries) -> sdf")
    x.add_argument("--out", help="file to write (default: beside the checkpoint, .ts or .onnx)")
    x.set_defaults(func=cmd_export)

    e = sub.add_parser("evaluate", help="evaluate methods: accuracy, safety, timing -> result records")
    e.add_argument("--method", required=True,
                   help=f"a method name ({', '.join(BUILTIN)} or a plugin's), a comma list, 'all', 'sensor' (every "
                        "sensor-track method), or module:Class")
    e.add_argument("--data", required=True, help="dataset directory DIR/<dataset>/<version>")
    e.add_argument("--split", default="test", help="split to evaluate on (default test)")
    e.add_argument("--observation", default="ideal",
                   help=f"observation profile the methods see, one of: {', '.join(PROFILES)} (default ideal; "
                        "docs/SENSORS.md)")
    _frame_options(e, 100, "frames (samples) chosen by seed")
    e.add_argument("--device", default="cpu", choices=("cpu", "cuda"),
                   help="where methods that can run on a GPU run (default cpu)")
    e.add_argument("--sizes", default="1000,5000,20000,50000", help="query counts timed (default 1000,5000,20000,50000)")
    e.add_argument("--warmup", type=int, default=10, help="warm-up calls per measurement (default 10)")
    e.add_argument("--runs", type=int, default=100, help="timed calls per measurement (default 100)")
    e.add_argument("--time-budget", type=float, default=10.0,
                   help="seconds per measurement before runs are cut (default 10; 0 = no limit)")
    e.add_argument("--no-timing", action="store_true", help="accuracy only")
    e.add_argument("--out", required=True, help="RESULT.json for one method; a directory for several")
    _method_options(e)
    e.set_defaults(func=cmd_evaluate, on_interrupt="the records of the methods that finished are kept")
    for command in sub.choices.values():
        command.add_argument("--verbose", action="store_true",
                             help="show what backends print (Warp's banner and kernel loads, driver warnings)")
    return p


def main(argv: list[str] | None = None) -> int:
    from generators.backends import VERBOSE_ENV

    args = None
    try:
        args = build_parser().parse_args(argv)
        if args.verbose:
            os.environ[VERBOSE_ENV] = "1"
        return args.func(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted: {getattr(args, 'on_interrupt', 'nothing was written')}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
