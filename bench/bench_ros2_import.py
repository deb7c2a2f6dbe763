"""`nametk logs import-ros2` throughput: MB of bag per second against the bare reader on the same file.

The input is a bag this benchmark writes (`toolkit.ros2.sim_bag`): `--trials` trials of
`--seconds` each from rendered sim scenes, streamed as a RealSense would (640x480 bgr8 colour at
30 Hz, 16UC1 depth aligned to colour at 15 Hz, camera info with every image, joint states at
50 Hz, an instruction per trial), in each storage format (MCAP, SQLite 3), uncompressed as
`ros2 bag record` writes by default. Each round, in alternating order, times on the same bag:

- `read`: rosbags' Reader over every message, bytes only (the storage layer);
- `read_deserialize`: the same plus CDR deserialisation of every message (the least any Python
  consumer of the bag does);
- `import`: `toolkit.ros2.importer.import_bags` into a fresh run folder (two passes over the
  bag, the bag's sha256, the pairing, one trial MCAP per instruction with its observation and
  film);
- `sha256`: hashing the bag's files alone (part of `import`), for scale.

MB/s = bag bytes / median wall time; CPU seconds (this process) beside. The ratio is
import MB/s over read_deserialize MB/s measured in the same run.

    python -m bench.bench_ros2_import --trials 4 --seconds 2 --rounds 3
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bench.machine import write_result
from toolkit.thread_pools import thread_pool_env

os.environ.update(thread_pool_env())

MAPPING = """
[camera]
view = "front"
color = "/camera/camera/color/image_raw"
color_info = "/camera/camera/color/camera_info"
depth = "/camera/camera/aligned_depth_to_color/image_raw"
depth_info = "/camera/camera/aligned_depth_to_color/camera_info"
world_frame = "base_link"
[robot]
joints = "/joint_states"
[instruction]
topic = "/instruction"
[trials]
kinds = ["naming", "manipulation"]
"""


def _bag(root: Path, storage: str, trials: int, seconds: float) -> Path:
    from toolkit.ros2.sim_bag import SimBagTrial, write_sim_bag
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.scene import sample_scene

    catalog = default_catalog()
    scenes = [sample_scene(100 + i, catalog, n_objects=1 if i % 2 == 0 else 7) for i in range(trials)]
    texts = ["The nickname of it is RainbowPup.", "pick up RainbowPup and place it on the box."]
    plan = [SimBagTrial(s, texts[i % 2], duration_s=seconds) for i, s in enumerate(scenes)]
    return write_sim_bag(root / f"bag_{storage}", plan, storage=storage).path


def _read(bag: Path, *, deserialize: bool) -> None:
    from toolkit.ros2.bag import open_bag

    with open_bag(bag) as opened:
        types = {t.topic: t.msgtype for t in opened.topics().values()}
        for topic, _, raw in opened.raw_messages():
            if deserialize:
                opened.deserialize(raw, types[topic])


def _import(bag: Path, mapping_path: Path, out: Path) -> None:
    from toolkit.ros2.importer import import_bags
    from toolkit.ros2.mapping import load_mapping

    shutil.rmtree(out, ignore_errors=True)
    import_bags([bag], load_mapping(mapping_path), out)


def _hash(bag: Path) -> None:
    from toolkit.ros2.bag import bag_sha256

    bag_sha256(bag)


def _timed(fn: Callable[[], None]) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def _bench_storage(root: Path, storage: str, args: argparse.Namespace) -> dict[str, Any]:
    from toolkit.ros2.bag import bag_size_bytes

    bag = _bag(root, storage, args.trials, args.seconds)
    mapping = root / "map.toml"
    mapping.write_text(MAPPING, encoding="utf-8")
    size = bag_size_bytes(bag)
    cases: dict[str, Callable[[], None]] = {
        "read": lambda: _read(bag, deserialize=False),
        "read_deserialize": lambda: _read(bag, deserialize=True),
        "import": lambda: _import(bag, mapping, root / f"run_{storage}"),
        "sha256": lambda: _hash(bag),
    }
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in cases}
    for r in range(args.rounds):
        order = list(cases) if r % 2 == 0 else list(reversed(cases))
        for name in order:
            times[name].append(_timed(cases[name]))
    rows = {}
    for name, runs in times.items():
        wall = statistics.median(w for w, _ in runs)
        cpu = statistics.median(c for _, c in runs)
        rows[name] = {
            "wall_s": round(wall, 3),
            "cpu_s": round(cpu, 3),
            "mb_per_s": round(size / 1e6 / wall, 1),
            "walls": [round(w, 3) for w, _ in runs],
        }
    trials_written = len(list((root / f"run_{storage}" / "trials").glob("*.mcap")))
    return {
        "bag_bytes": size,
        "trials": trials_written,
        "rows": rows,
        "ratio_import_vs_read_deserialize": round(
            rows["import"]["mb_per_s"] / rows["read_deserialize"]["mb_per_s"], 3
        ),
        "ratio_import_vs_read": round(rows["import"]["mb_per_s"] / rows["read"]["mb_per_s"], 3),
        "cpu_ratio_import_vs_read_deserialize": round(
            rows["read_deserialize"]["cpu_s"] / max(rows["import"]["cpu_s"], 1e-9), 3
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--storage", nargs="+", default=["mcap", "sqlite3"])
    args = parser.parse_args()
    results: dict[str, Any] = {
        "trials": args.trials,
        "seconds_per_trial": args.seconds,
        "rounds": args.rounds,
    }
    with tempfile.TemporaryDirectory(prefix="bench_ros2_") as tmp:
        for storage in args.storage:
            results[storage] = found = _bench_storage(Path(tmp), storage, args)
            for name, row in found["rows"].items():
                print(
                    f"{storage:<8} {name:<17} {row['mb_per_s']:>7.1f} MB/s  {row['wall_s']:.2f} s wall  "
                    f"{row['cpu_s']:.2f} s CPU"
                )
            print(
                f"{storage:<8} import / read+deserialize: {found['ratio_import_vs_read_deserialize']:.2f} "
                f"(CPU {found['cpu_ratio_import_vs_read_deserialize']:.2f}); "
                f"import / read: {found['ratio_import_vs_read']:.2f}; "
                f"{found['bag_bytes'] / 1e6:.0f} MB bag, {found['trials']} trials"
            )
    path = write_result("ros2_import", results, "rosbags", "mcap")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
