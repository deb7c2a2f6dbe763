"""`nametk view --save`: MB of MCAP per second against Rerun's own importer, and peak memory on a
300-trial run against a 30-trial run.

Throughput. The input is a recorded run (default `out/demo/run`, what `nametk demo` writes: 21
trials, naming and manipulation). Each round, in alternating order, times

- `view_cli`: `nametk view RUN --save out.rrd` as a process (Python start-up and imports included:
  what a user waits for);
- `view_library`: `toolkit.view.playback.save_rrd` in this process (the conversion alone);
- `mcap_convert`: `rerun mcap convert FILE -o FILE.rrd` for every trial file of the run, one
  process per file (the importer takes one file), back to back.

All three read the same MCAP bytes; MB/s = the run's MCAP bytes / the median wall time; CPU time
(user + system of the processes, this process's for `view_library`) is reported beside it. They
do not do the same work: the importer copies images and transforms into their archetypes and
keeps JSON as bytes, `view` also encodes each RGB image as PNG, back-projects point clouds,
draws boxes, writes text and sends a blueprint per trial.

Memory. A synthetic run folder of N trials (30 and 300) whose `trials/sNNNN.mcap` are symlinks to
the recorded run's trial files, cycled (each file appears N / 21 times; the trial ids inside the
files repeat), with a `trials.parquet` naming them; `nametk view --save` runs on each in a fresh
process, which reports its own peak RSS and that of Rerun's receiver (its child, which writes the
.rrd). Flat means the 300-trial peaks are close to the 30-trial ones.

    python -m bench.bench_view --run out/demo/run --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.machine import write_result
from toolkit.thread_pools import thread_pool_env

os.environ.update(thread_pool_env())


def _nametk() -> list[str]:
    script = Path(sys.executable).with_name("nametk")
    return [str(script)] if script.exists() else [sys.executable, "-c", "from toolkit.cli import app; app()"]


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _self_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _time(fn: Any, cpu: Any) -> tuple[float, float]:
    c0, t0 = cpu(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, cpu() - c0


def throughput(run: Path, rounds: int, tmp: Path) -> dict[str, Any]:
    from toolkit.view.playback import save_rrd, trial_sources
    from toolkit.view.serve import rerun_binary

    sources = trial_sources(run)
    files = [s.path for s in sources]
    mcap_mb = sum(f.stat().st_size for f in files) / 1e6
    rerun = str(rerun_binary())

    def view_cli() -> None:
        subprocess.run(
            [*_nametk(), "view", str(run), "--save", str(tmp / "cli.rrd")], check=True, capture_output=True
        )

    def view_library() -> None:
        report = save_rrd(sources, tmp / "lib.rrd")
        assert report.ok, report.failed

    def mcap_convert() -> None:
        for i, f in enumerate(files):
            subprocess.run(
                [rerun, "mcap", "convert", str(f), "-o", str(tmp / f"c{i}.rrd"), "--application-id", "bench"],
                check=True,
                capture_output=True,
            )

    jobs = {
        "view_cli": (view_cli, _children_cpu_s),
        "view_library": (view_library, lambda: _self_cpu_s() + _children_cpu_s()),
        "mcap_convert": (mcap_convert, _children_cpu_s),
    }
    view_library()  # warm imports and the page cache once
    wall: dict[str, list[float]] = {k: [] for k in jobs}
    cpu: dict[str, list[float]] = {k: [] for k in jobs}
    for r in range(rounds):
        order = list(jobs) if r % 2 == 0 else list(reversed(jobs))
        for name in order:
            w, c = _time(*jobs[name])
            wall[name].append(w)
            cpu[name].append(c)
            print(f"  round {r + 1} {name:<13} {w:6.2f} s wall  {c:6.2f} s CPU", flush=True)
    sizes = {
        "view_rrd_mb": (tmp / "cli.rrd").stat().st_size / 1e6,
        "mcap_convert_rrd_mb": sum((tmp / f"c{i}.rrd").stat().st_size for i in range(len(files))) / 1e6,
    }
    med = {k: statistics.median(v) for k, v in wall.items()}
    return {
        "run": str(run),
        "trials": len(files),
        "mcap_mb": round(mcap_mb, 3),
        "rounds": rounds,
        "wall_s": {k: [round(x, 3) for x in v] for k, v in wall.items()},
        "cpu_s": {k: [round(x, 3) for x in v] for k, v in cpu.items()},
        "median_wall_s": {k: round(v, 3) for k, v in med.items()},
        "mb_per_s": {k: round(mcap_mb / v, 2) for k, v in med.items()},
        "ratio_view_cli_to_convert": round(med["mcap_convert"] / med["view_cli"], 3),
        "ratio_view_library_to_convert": round(med["mcap_convert"] / med["view_library"], 3),
        "median_cpu_s": {k: round(statistics.median(v), 3) for k, v in cpu.items()},
        **{k: round(v, 2) for k, v in sizes.items()},
    }


def synthetic_run(source_run: Path, n: int, out: Path) -> Path:
    """A run folder of `n` trials whose files are symlinks to `source_run`'s, cycled."""
    import pandas as pd

    from toolkit.view.playback import trial_sources

    files = [s.path.resolve() for s in trial_sources(source_run)]
    (out / "trials").mkdir(parents=True)
    rows = []
    for i in range(n):
        name = f"s{i:04d}"
        (out / "trials" / f"{name}.mcap").symlink_to(files[i % len(files)])
        rows.append({"trial_id": name, "file": f"trials/{name}.mcap", "status": "finished"})
    pd.DataFrame(rows).to_parquet(out / "trials.parquet")
    return out


def measure_memory(run: Path, out: Path) -> None:
    """Run in a fresh process: `nametk view RUN --save OUT` in-process, then print peak RSS (MB)
    of this process and of its children (Rerun's receiver) as JSON."""
    from typer.testing import CliRunner

    from toolkit.cli import app

    t0 = time.perf_counter()
    result = CliRunner().invoke(app, ["view", str(run), "--save", str(out)])
    assert result.exit_code == 0, result.output
    print(
        json.dumps(
            {
                "wall_s": round(time.perf_counter() - t0, 2),
                "self_peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                "receiver_peak_rss_mb": round(
                    resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, 1
                ),
                "rrd_mb": round(out.stat().st_size / 1e6, 1),
            }
        )
    )


def memory(run: Path, sizes: list[int], tmp: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for n in sizes:
        synthetic = synthetic_run(run, n, tmp / f"run{n}")
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "bench.bench_view",
                "--measure-memory",
                str(synthetic),
                str(tmp / f"m{n}.rrd"),
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        out[str(n)] = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"  {n} trials: {out[str(n)]}", flush=True)
        (tmp / f"m{n}.rrd").unlink()
        shutil.rmtree(synthetic)
    small, large = str(sizes[0]), str(sizes[-1])
    return {
        "input": "symlinks to the recorded run's trial files, cycled, with a trials.parquet naming them",
        "by_trials": out,
        "self_peak_ratio": round(out[large]["self_peak_rss_mb"] / out[small]["self_peak_rss_mb"], 3),
        "receiver_peak_ratio": round(
            out[large]["receiver_peak_rss_mb"] / out[small]["receiver_peak_rss_mb"], 3
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("out/demo/run"))
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--sizes", type=int, nargs=2, default=[30, 300])
    parser.add_argument(
        "--measure-memory", nargs=2, type=Path, metavar=("RUN", "OUT"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.measure_memory:
        measure_memory(*args.measure_memory)
        return
    with tempfile.TemporaryDirectory(prefix="bench-view-") as tmp:
        print("throughput:", flush=True)
        result = {"throughput": throughput(args.run, args.rounds, Path(tmp))}
        for f in Path(tmp).glob("*.rrd"):
            f.unlink()
        print("memory:", flush=True)
        result["memory"] = memory(args.run, list(args.sizes), Path(tmp))
    path = write_result("view", result, "rerun-sdk", "mcap", "opencv-python-headless")
    print(json.dumps(result, indent=2))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
