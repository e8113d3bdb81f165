"""``python cli.py plan``: its arguments and its handler."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from commands.options import draw_options, method_names, method_options, parse_params, scoring_draw
from core.errors import UserError
from generators.sensors.profiles import PROFILES

NAME = "plan"
HELP = "IRB120 motion planning around a moving person through SDF methods (OMPL)"
ORACLE_EXACT = ("exact-gt", "trimesh-gt")     # exact fields: no error to calibrate, a zero margin


def add_arguments(parser) -> None:
    parser.add_argument("--method", default="exact-gt,posefilm,capsules19,nearest-point,aabb",
                        help="a method name, a comma list, or 'all' (every registered method, as in evaluate); "
                             "default: exact-gt,posefilm,capsules19,nearest-point,aabb")
    parser.add_argument("--scenes", type=int, default=50, help="seeded scenes (default 50)")
    parser.add_argument("--seed", type=int, default=0,
                        help="with --public-split: the scene family (default 0); otherwise the family is the withheld "
                             "draw's seed, drawn when the methods are built")
    draw_options(parser, 8, "the people come from a withheld test draw beside it; default: a procedural forward arm "
                            "raise per scene, drawn from the scene family")
    parser.add_argument("--split", default="test",
                        help="with --public-split --data: the split the people come from (one that stores meshes; "
                             "default test)")
    parser.add_argument("--planner", default="rrtconnect", choices=("rrtconnect", "rrt"))
    parser.add_argument("--margin", default="0.03",
                        help="safety margin in metres (default 0.03), or 'calibrated': each method's margin from its "
                             "calibration record in --calibration (exact-gt and trimesh-gt keep 0)")
    parser.add_argument("--calibration", help="with --margin calibrated: the folder of calibration records "
                                              "(python cli.py calibrate --out DIR)")
    parser.add_argument("--alpha", type=float, default=0.01, help="with --margin calibrated: the violation rate (default 0.01)")
    parser.add_argument("--margin-variant", default="best", choices=("best", "global", "per_band", "normalised"),
                        help="with --margin calibrated: which margin (default best: the least clearance given up on val)")
    parser.add_argument("--observation", default="ideal",
                        help=f"how the robot sees the person, one of: {', '.join(PROFILES)} (default ideal)")
    parser.add_argument("--out", required=True, help="RESULT.json (schemas/planning_result.schema.json)")
    parser.add_argument("--render", help="the executed paths of one scene: FILE.png (a strip per method) or FILE.gif "
                                         "(an animation)")
    parser.add_argument("--render-scene", type=int, default=0, help="the scene --render draws (default 0)")
    method_options(parser)


def run(args) -> int:
    from baselines.registry import make_method
    from benchmark.planning.execute import PlanningConfig
    from benchmark.planning.run import planning_table, run_planning, write_record

    names = method_names(args.method, args.observation)
    if not 0 < args.alpha < 1:
        raise UserError(f"--alpha {args.alpha}: give a violation rate between 0 and 1, e.g. 0.01")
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
            fixed = math.nan
        if not (math.isfinite(fixed) and fixed >= 0):
            raise UserError(f"--margin {args.margin!r}: give a margin of zero or more metres (0.03) or 'calibrated'")
    config = PlanningConfig(planner=args.planner, margin=fixed)
    params = parse_params(args.param or [], names)
    built = [make_method(name, params.get(name)) for name in names]   # before the draw exists
    people, draw, seed = _people_and_scenes(args)
    drawn = {}

    def keep(scene, method, outcome):
        if args.render and scene.index == args.render_scene:
            drawn[method] = (scene, outcome)

    log = None if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    record = run_planning(built, args.scenes, seed, config, log, keep, people, args.observation, margins)
    write_record(Path(args.out), {**record, "draw": draw.sealed()})   # written once every scene has run
    print(planning_table(record))
    print(f"wrote {args.out}")
    if args.render:
        from pictures.planning import render_runs

        if not drawn:
            raise UserError(f"--render-scene {args.render_scene} is not among the {args.scenes} scenes run")
        scene = next(iter(drawn.values()))[0]
        print(f"picture: {render_runs(scene, {m: o for m, (_, o) in drawn.items()}, Path(args.render))}")
    return 0


def _people_and_scenes(args):
    """``(people, draw, scene family)``: with ``--public-split``, ``--data``'s split (or the
    procedural person) and ``--seed``; otherwise a withheld draw drawn now: a test split beside
    ``--data`` whose seed is also the scene family, or (no ``--data``) the scene family alone,
    each scene's procedural person drawn from it."""
    from benchmark.harness.fresh_draw import Draw, fresh_seed, procedural_block, public_block
    from benchmark.planning.scene import PERSON_MOTION, DatasetPeople

    if args.data:
        draw = scoring_draw(args)
        people = DatasetPeople(draw.path, args.split if args.public_split else "test")
        return people, draw, args.seed if draw.seed is None else draw.seed
    what = f"procedural {PERSON_MOTION}, a person per scene"
    if args.public_split:
        return None, Draw(Path("."), public_block({"name": what, "version": None, "content_hash": None}), None), args.seed
    seed = fresh_seed(args.seed)
    print("withheld draw: a scene family drawn now (its seed is revealed in the record once every scene has run)",
          file=sys.stderr)
    return None, Draw(Path("."), procedural_block(what, args.scenes), seed), seed
