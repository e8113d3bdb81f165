"""What several commands share: the argument parser that fails in one line, the values and
options more than one command takes, and how a command writes a JSON file it was asked for."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from baselines.registry import BUILTIN, available, load_class
from core.errors import UserError
from core.files import write_json


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise UserError(f"{self.prog}: {message} (see --help)")


def parse_ratios(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected TRAIN/VAL/TEST like 0.9/0.05/0.05, got {text!r}") from None
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers TRAIN/VAL/TEST, got {text!r}")
    return parts


def env(name: str, wanted: bool) -> str | None:
    """An environment variable's value, only where the command needs it."""
    return os.environ.get(name) if wanted else None


def dataset_arg(args) -> Path:
    """The dataset of ``validate`` and ``show``: ``--data DIR`` as in every other command, or
    (the old spelling, kept for one release) the directory as the positional argument."""
    if args.path and args.data and Path(args.path) != Path(args.data):
        raise UserError(f"two datasets given ({args.path} and --data {args.data}); give one, with --data")
    if not (args.path or args.data):
        raise UserError("give the dataset directory with --data DIR/<dataset>/<version>")
    return Path(args.data or args.path)


def parse_sizes(text: str) -> tuple[int, ...]:
    """``--sizes 1000,20000``: query counts, each at least 1 (an empty list times nothing)."""
    try:
        sizes = tuple(int(s) for s in text.split(",") if s)
    except ValueError:
        sizes = None
    if sizes is None or any(n < 1 for n in sizes):
        raise UserError(f"--sizes {text!r}: expected query counts of at least 1, like 1000,20000")
    return sizes


def write_json_out(out: str | None, payload: dict) -> None:
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        write_json(Path(out), payload)
        print(f"wrote {out}", file=sys.stderr)


def parse_params(pairs: list[str], names: list[str]) -> dict[str, dict[str, str]]:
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


def method_names(text: str, observation: str | None = None) -> list[str]:
    """``--method``: names, comma-separated, where ``all`` stands for every registered method and
    ``sensor`` for every sensor-track one (each name once, in the order given). With
    ``observation`` (a profile's name), ``all`` and ``sensor`` stand only for the methods that
    can run under it (a method that requires cameras cannot under ``ideal``); the others are
    named in one line on stderr. A method named explicitly is always kept."""
    names: list[str] = []
    left_out: list[str] = []
    gives = _profile_gives(observation)
    for item in (n for n in text.split(",") if n):
        if item in ("all", "sensor"):
            for n in available():
                track, requires = _facts(n)
                if item == "sensor" and track != "sensor":
                    continue
                (names if requires <= gives else left_out).append(n)
        else:
            names.append(item)
    if left_out:
        print(f"not applicable under {observation}: {', '.join(dict.fromkeys(left_out))} (they need cameras; "
              "use a camera profile such as --observation tof-1)", file=sys.stderr)
    if not names:
        raise UserError("--method is empty; give a name, a comma list, 'all' or 'sensor'")
    return list(dict.fromkeys(names))


def _profile_gives(observation: str | None) -> frozenset[str]:
    """The inputs a profile gives (every input when ``None``: nothing is left out)."""
    from core.types import INPUTS
    from generators.sensors.profiles import PROFILES

    if observation is None or observation not in PROFILES:
        return INPUTS
    return INPUTS if PROFILES[observation].cameras else INPUTS - {"cameras"}


def _facts(name: str) -> tuple[str, frozenset[str]]:
    """A method's track and ``requires``: a built-in's from its class, a plugin's asked of it in
    its own process (plugin code is never imported into the harness)."""
    if name in BUILTIN:
        cls = load_class(BUILTIN[name])
        return ("oracle" if "mesh" in cls.inputs else "sensor"), frozenset(cls.requires)
    from benchmark.harness.runner import Isolation, WorkerMethod, default_isolation

    with WorkerMethod(name, None, "cpu", Isolation(default_isolation())) as method:
        return method.track, method.requires


def isolation_options(parser: argparse.ArgumentParser) -> None:
    """``--isolation`` and ``--call-timeout``, as every command that runs methods for a record takes them."""
    parser.add_argument("--isolation", choices=("sandbox", "landlock", "process", "none"),
                        help="where each method runs: sandbox (its own process under bubblewrap, no capability, uid "
                             "65534, no network, only the system, Python and the repository's code readable; the "
                             "default where bubblewrap works), landlock (its own process restricted by Landlock to the "
                             "same; the default elsewhere on Linux 6.7+), process (its own process, unwalled: never "
                             "ranked), none (in this process, for debugging: the leaderboard refuses such records "
                             "unless given --allow-unisolated)")
    parser.add_argument("--call-timeout", type=float, default=120.0,
                        help="seconds one call into a method may take before it is stopped and its record fails, "
                             "naming the frame (default 120)")
    parser.add_argument("--memory-limit", type=float, default=12.0,
                        help="GiB of address space each method's process may map (default 12; trimesh-gt's 20K-point "
                             "query maps 7)")


def isolation_from(args, hidden: tuple[Path, ...], log_dir: Path | None):
    """The :class:`benchmark.harness.runner.Isolation` of ``--isolation`` / ``--call-timeout``."""
    from benchmark.harness.runner import Isolation, default_isolation
    from benchmark.harness.sandbox import Limits

    if not args.memory_limit > 0:
        raise UserError(f"--memory-limit must be a positive number of GiB, got {args.memory_limit}")
    return Isolation(args.isolation or default_isolation(), args.call_timeout, hidden, log_dir,
                     Limits(memory_bytes=int(args.memory_limit * (1 << 30))))


def draw_options(parser: argparse.ArgumentParser, sequences: int, data_help: str) -> None:
    """``--data``, ``--public-split``, ``--draw-dir``, ``--draw-sequences`` and ``--workers``:
    where a track's scoring set comes from (:func:`scoring_draw`)."""
    parser.add_argument("--data", help=f"the public dataset DIR/<dataset>/<version> whose config the withheld draw takes "
                                       f"({data_help})")
    parser.add_argument("--public-split", action="store_true",
                        help="score on --data's own splits instead of a withheld draw: the records say 'public split' "
                             "and are never ranked (for development)")
    parser.add_argument("--draw-dir", default="data/draws",
                        help="where withheld draws are generated, as DRAW_DIR/seed-S/ (default data/draws; no method "
                             "sees it)")
    parser.add_argument("--draw-sequences", type=int, default=sequences,
                        help=f"sequences of a withheld procedural draw (default {sequences}; recorded takes: the public "
                             "dataset's takes of the splits scored)")
    parser.add_argument("--workers", type=int, default=1, help="processes generating a withheld draw (default 1)")


def scoring_draw(args, splits: tuple[str, ...] = ("test",), **default_config):
    """The :class:`benchmark.harness.fresh_draw.Draw` a track scores on: ``--data``'s own splits with
    ``--public-split`` (never ranked), else a withheld draw of ``splits`` generated now beside
    ``--data`` (or the default config with ``default_config``'s fields). Call it once every
    method is built."""
    from benchmark.harness.fresh_draw import Draw, default_public, public_block, withheld_draw
    from dataset.reader import read_card, require_valid

    if args.public_split:
        if not args.data:
            raise UserError("--public-split scores on a public dataset's splits: give it with --data")
        return Draw(Path(args.data), public_block(read_card(Path(args.data))), None)
    if args.draw_sequences < len(splits):
        raise UserError(f"--draw-sequences {args.draw_sequences}: a draw of {' and '.join(splits)} needs at least "
                        f"{len(splits)}")
    public = read_card(require_valid(Path(args.data))) if args.data else default_public(**default_config)
    return withheld_draw(public, Path(args.draw_dir), splits, args.draw_sequences, args.workers,
                         progress=not args.quiet)


def build_each(names: list[str], params: dict, device: str, isolation) -> None:
    """Build and close every method of ``names`` where ``isolation`` says, before any draw exists:
    a bad name or parameter stops the command here (a :class:`UserError`)."""
    from benchmark.harness.runner import close_method, open_method

    for name in names:
        close_method(open_method(name, params.get(name), device, isolation))


def require_test_split(args) -> None:
    """A withheld draw is a test split: ``--split`` other than test needs ``--public-split``."""
    if args.split != "test" and not args.public_split:
        raise UserError(f"--split {args.split}: a withheld draw is a test split; add --public-split to score on "
                        f"--data's {args.split} split (never ranked)")


def hidden_folders(args, *more: Path) -> tuple[Path, ...]:
    """The folders no method's worker may read: the draws, the public dataset's parent and ``more``."""
    return tuple(p.resolve() for p in (Path(args.draw_dir), *more, *((Path(args.data).parent,) if args.data else ())))


def read_config(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"config file {path} does not exist") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"config file {path} is not valid JSON: {exc}") from None


def method_options(parser: argparse.ArgumentParser) -> None:
    """``--param`` and ``--quiet``, as every command that runs methods takes them."""
    parser.add_argument("--param", action="append", metavar="KEY=VALUE",
                        help="method parameter (repeatable); METHOD.KEY=VALUE with several methods")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def frame_options(parser: argparse.ArgumentParser, frames: int, what: str) -> None:
    """``--frames``, ``--queries`` and ``--seed``: which frames and queries a command runs on."""
    parser.add_argument("--frames", type=int, default=frames, help=f"{what} (default {frames})")
    parser.add_argument("--queries", type=int, default=1000, help="queries per frame, subsampled per stratum (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="chooses the frames and queries (default 0)")
