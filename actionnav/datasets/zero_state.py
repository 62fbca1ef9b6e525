"""A view of a sim LeRobotDataset whose `observation.state` is zero.

Our sim datasets record the world pose as `observation.state`. FlowDiT does not read it, but LeRobot's
`diffusion` and `multi_task_dit` always condition on a state, and a world pose is both simulator truth
and, in the training scenes, a shortcut to the action. This view gives such a policy a state with no
information in it, so it sees what FlowDiT sees (the cameras and, for `multi_task_dit`, the instruction);
evaluate it with `--env.expose_pose=false`, which zeroes the env's `agent_pos` the same way.

    python -m actionnav.datasets.zero_state --src data/g1_450 --dst data/g1_450_zero_state

Videos and the other metadata are hard-linked (copied across file systems), never modified; only the
frame tables and the state statistics are rewritten. The view is built in a temporary folder and
renamed into place, so an interrupted run leaves nothing that looks finished; a rerun rebuilds it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from actionnav import schema

SKIP = ("feature_cache", "frame_cache")  # FlowDiT's training caches: a state-reading baseline needs neither
STATE_STATS = f"stats/{schema.STATE}/"


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _zeros_like(value):
    return [_zeros_like(v) for v in value] if isinstance(value, list) else (None if value is None else type(value)(0))


def _zero_column(table: pa.Table, name: str) -> pa.Table:
    """`name` with every value (a list or a scalar per row) replaced by zeros of the same shape and type."""
    col = table.column(name)
    new = pa.array([_zeros_like(v) for v in col.to_pylist()], type=col.type)
    return table.set_column(table.schema.get_field_index(name), table.schema.field(name), new)


def _rewrite_parquet(src: Path, dst: Path, columns: list[str]) -> None:
    table = pq.read_table(src)
    for name in columns:
        table = _zero_column(table, name)
    dst.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, dst)


def _zero_stats(stats: dict) -> dict:
    out = dict(stats)
    out[schema.STATE] = {k: (v if k == "count" else np.zeros_like(np.asarray(v, dtype=float)).tolist())
                         for k, v in stats[schema.STATE].items()}
    return out


def build_zero_state_view(src: Path, dst: Path) -> Path:
    """Write the view of `src` at `dst` (replacing an earlier view there) and return `dst`."""
    src, dst = Path(src).resolve(), Path(dst).resolve()
    info_path = src / "meta" / "info.json"
    if not info_path.is_file():
        raise FileNotFoundError(f"{src} is not a LeRobotDataset (no meta/info.json): pass the dataset's root folder")
    if schema.STATE not in json.loads(info_path.read_text())["features"]:
        raise ValueError(f"{src} has no {schema.STATE!r} feature: there is nothing to zero")
    if dst == src or src in dst.parents:
        raise ValueError(f"--dst {dst} must lie outside --src {src}")
    tmp = dst.parent / f".{dst.name}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    for path in sorted(p for p in src.rglob("*") if p.is_file()):
        rel = path.relative_to(src)
        if rel.parts[0] in SKIP:
            continue
        out = tmp / rel
        if rel.parts[0] == "data" and path.suffix == ".parquet":
            _rewrite_parquet(path, out, [schema.STATE])
        elif rel.parts[:2] == ("meta", "episodes") and path.suffix == ".parquet":
            names = [c for c in pq.read_schema(path).names if c.startswith(STATE_STATS) and not c.endswith("/count")]
            _rewrite_parquet(path, out, names)
        elif rel.as_posix() == "meta/stats.json":
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(_zero_stats(json.loads(path.read_text())), indent=4))
        else:
            _link(path, out)
    shutil.rmtree(dst, ignore_errors=True)
    tmp.rename(dst)
    return dst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", type=Path, required=True, help="a sim LeRobotDataset")
    ap.add_argument("--dst", type=Path, required=True, help="where the view goes")
    a = ap.parse_args(argv)
    print(build_zero_state_view(a.src, a.dst))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
