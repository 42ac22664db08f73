"""
Wall-clock time of the README's main job with one PyTorch thread and with PyTorch's default (one per core),
on a quiet machine and beside one busy process (a CPU-bound loop this script starts, standing in for any other
job that shares the machine).

    python -m benchmarks.probes.threads --out docs/benchmarks/threads.json

Each setting runs the same command in a fresh process, one after the other (never two at a time); the table
gives each wall-clock time and, per condition, the ratio default / one thread (above 1: one thread is faster).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.runner.results import write_text_atomic

MAIN_JOB = [
    "--algo",
    "intsac",
    "--env",
    "Pendulum-v1",
    "--n-bins",
    "9",
    "-n",
    "6000",
    "--eval-freq",
    "2000",
    "--eval-episodes",
    "10",
]
THREADS = {"1 thread": ["--num-threads", "1"], "default": ["--num-threads", "-1"]}
BUSY_LOOP = "while True:\n    pass\n"


def time_job(job: list[str], threads: list[str]) -> float:
    """Seconds of wall-clock time of ``python -m sb3_intsac.train <job> <threads>`` in a fresh process."""
    with tempfile.TemporaryDirectory(prefix="sb3_intsac_threads_") as folder:
        command = [sys.executable, "-m", "sb3_intsac.train", *job, *threads, "-f", folder, "--seed", "0"]
        start = time.perf_counter()
        subprocess.run(
            command,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=folder,
            env={key: value for key, value in os.environ.items() if key != "OMP_NUM_THREADS"},
        )
        return time.perf_counter() - start


def measure(job: list[str], conditions: list[str]) -> list[dict[str, Any]]:
    """Every (condition, threads) pair once: ``alone``, and ``beside a busy process``."""
    rows = []
    for condition in conditions:
        busy = subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) if condition == "beside a busy process" else None
        try:
            for name, threads in THREADS.items():
                seconds = time_job(job, threads)
                rows.append(dict(condition=condition, threads=name, seconds=round(seconds, 1)))
                print(f"  {condition}, {name}: {seconds:.0f} s", flush=True)
        finally:
            if busy is not None:
                busy.kill()
                busy.wait()
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per condition the two times and the ratio default / one thread."""
    lines = ["| condition | 1 thread | default threads | default / 1 thread |", "|---|---|---|---|"]
    for condition in dict.fromkeys(row["condition"] for row in rows):
        times = {row["threads"]: row["seconds"] for row in rows if row["condition"] == condition}
        lines.append(
            f"| {condition} | {times['1 thread']:.0f} s | {times['default']:.0f} s | "
            f"{times['default'] / times['1 thread']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.probes.threads``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.probes.threads", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, help="a JSON file for the measurements (and the table beside it, .md)")
    parser.add_argument("--timesteps", type=int, default=6000, help="-n of the job (default: the README's 6000)")
    parser.add_argument(
        "--conditions", nargs="+", default=["alone", "beside a busy process"], choices=["alone", "beside a busy process"]
    )
    args = parser.parse_args(argv)
    job = [*MAIN_JOB]
    job[job.index("-n") + 1] = str(args.timesteps)
    rows = measure(job, args.conditions)
    text = table(rows)
    print(text)
    if args.out is not None:
        command = ["python", "-m", "benchmarks.probes.threads", *(sys.argv[1:] if argv is None else argv)]
        write_text_atomic(
            args.out, json.dumps(dict(command=command, job=job, cpu_count=os.cpu_count(), rows=rows), indent=1) + "\n"
        )
        write_text_atomic(args.out.with_suffix(".md"), f"```bash\n{' '.join(command)}\n```\n\n{text}\n")


if __name__ == "__main__":
    main()
