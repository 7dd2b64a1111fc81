"""`make bench`: engine and writer throughput on synthetic strip rigs
(bench/rigs.py), with the machine's own yardsticks measured in the same run.

Prints, per rig size, vertex-frames/s of every method (best of a few passes,
start-up excluded), the ratio to a per-vertex Python loop and to numpy's copy
bandwidth bound for writing float64 (x, y), PSD and CCM with each pose-space
scope and interpolation (per_cluster against global, gaussian against
linear) on the 20,000-vertex strip, the same on crowd rigs the engine
was not tuned on (bench/rigs_unseen.py), how the cost grows with vertices,
bones and frames, the command line's rates timed from outside (strip and crowd
rigs, a fresh process per run, start-up subtracted), the peak RSS of a
streamed npy run (in a child process), PNG/SVG/CSV frames/s with 1 and N
jobs, in-process and from outside, and `ccm batch`'s throughput over a small
library (local pool of 1 and N workers, a Dask LocalCluster) against the same
jobs as separate `ccm deform` processes.

    .venv/bin/python bench/bench.py [--quick] [--batch]   (--batch: that section alone)
"""

from __future__ import annotations

import argparse
import json
import os

# As the command line does (ccm_cli/cli.py), before numpy loads OpenBLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from rigs import strip_anim, strip_rig  # noqa: E402
from rigs_unseen import crowd_anim, crowd_rig  # noqa: E402

from ccm_cli import formats, pipeline  # noqa: E402
from ccm_cli import run as runs  # noqa: E402
from ccm_cli.model import RigData  # noqa: E402
from ccm_cli.parallel import default_jobs, start_method  # noqa: E402

METHODS = ("lbs", "psd", "ccm", "dqs")
#: The crowd rigs' random cluster samples sit at poses that bend joints some
#: of their clusters do not hang from: per_cluster refuses those (a pose at
#: the rest point of the cluster's own pose space), so CCM runs global there.
CROWD_METHODS = ("lbs", "psd", "ccm:pose_space=global", "dqs")
#: Pose-space options against each other (the strip's PSD group spans every
#: joint, so PSD has no linear row).
POSE_SPACE_SPECS = (
    "ccm",
    "ccm:pose_space=global",
    "ccm:interpolation=linear",
    "psd",
    "psd:pose_space=global",
)


def build(n, bones, frames):
    rig = RigData.from_rig(formats.parse_rig(strip_rig(n, bones)))
    anim = formats.parse_anim(strip_anim(bones, frames))
    return rig, pipeline.Animator(rig, anim)


def build_crowd(n, bones, frames, seed):
    rig = RigData.from_rig(formats.parse_rig(crowd_rig(n, bones, seed=seed)))
    anim = formats.parse_anim(crowd_anim(bones, frames, seed=seed))
    return rig, pipeline.Animator(rig, anim)


def engine_rate(rig, animator, spec, repeats):
    """Best vertex-frames/s over ``repeats`` full passes (the machine is shared),
    after one untimed pass: building the method and the buffers kept between
    chunks is start-up."""
    return method_rate(rig, animator, pipeline.parse_spec(spec).build(rig), repeats)


def pass_seconds(evaluator):
    """Seconds of one full pass of ``evaluator``."""
    t = time.perf_counter()
    for _chunk in evaluator.run():
        pass
    return time.perf_counter() - t


def pose_space_rates(rig, animator, specs, repeats):
    """Vertex-frames/s of each of ``specs``, the best of ``repeats`` passes,
    the specs' passes interleaved (a slow spell of the shared machine falls on
    all alike, so their ratios keep their sign), after one untimed pass each."""
    evaluators = []
    for spec in specs:
        method = pipeline.parse_spec(spec).build(rig)
        evaluators.append(pipeline.Evaluator(rig, animator, [method]))
        pass_seconds(evaluators[-1])
    best = best_interleaved([partial(pass_seconds, e) for e in evaluators], repeats)
    return [rig.n * animator.count / t for t in best]


class BlockSparseLBS:
    """The plain-numpy yardstick for LBS (issue #19): vertices grouped in runs
    that share one set of bones, each run multiplied only by those bones, one
    GEMM per run, through the same evaluator (poses, world and skinning
    matrices, chunks) as the engine's methods."""

    name = "lbs-block-sparse"

    def __init__(self, rig):
        used = rig.weights > 0
        homo = np.concatenate([rig.rest, np.ones((rig.n, 1))], axis=1)
        change = np.nonzero((used[1:] != used[:-1]).any(axis=1))[0] + 1
        cuts = [0, *change.tolist(), rig.n]
        self.n = rig.n
        self.runs = []
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
            bones = np.nonzero(used[lo])[0]
            w = rig.weights[lo:hi, bones]
            g = (w[:, :, None] * homo[lo:hi, None, :]).reshape(hi - lo, -1).T
            self.runs.append((lo, hi, bones, np.ascontiguousarray(g)))

    def check(self, chunk):
        pass

    def evaluate(self, chunk):
        f = len(chunk)
        rows = chunk.skin[:, :, :2, :].transpose(0, 2, 1, 3)  # (F, 2, B, 3)
        out = np.empty((f, self.n, 2))
        for lo, hi, bones, g in self.runs:
            product = rows[:, :, bones].reshape(2 * f, -1) @ g
            out[:, lo:hi] = product.reshape(f, 2, hi - lo).transpose(0, 2, 1)
        return out


def method_rate(rig, animator, method, repeats):
    """`engine_rate` for a built method object."""
    evaluator = pipeline.Evaluator(rig, animator, [method])
    times = []
    for _ in range(repeats + 1):
        t = time.perf_counter()
        for _chunk in evaluator.run():
            pass
        times.append(time.perf_counter() - t)
    return rig.n * animator.count / min(times[1:])


def interleaved_rates(rig, animator, methods, repeats):
    """Vertex-frames/s of each built method, best of ``repeats`` passes taken
    in turn (one pass of each, then again), after one untimed pass each."""
    evaluators = [pipeline.Evaluator(rig, animator, [m]) for m in methods]
    best = [np.inf] * len(methods)
    for r in range(repeats + 1):
        for i, evaluator in enumerate(evaluators):
            t = time.perf_counter()
            for _chunk in evaluator.run():
                pass
            if r:
                best[i] = min(best[i], time.perf_counter() - t)
    return [rig.n * animator.count / b for b in best]


class Spinner:
    """A CPU-bound process holding one core while the block runs."""

    def __enter__(self):
        self.proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        return self

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait()


def startup_seconds(repeats):
    """Best wall seconds of ``ccm validate`` on the shipped cylinder sample."""
    sample = HERE.parent / "samples" / "cylinder"
    args = ["validate", sample / "rig.json", sample / "anim.json"]
    return min(cli_time(args) for _ in range(repeats))


def python_loop_rate(rig, animator, frames=3):
    """A straightforward per-vertex LBS loop, the yardstick the engine replaces."""
    from ccm_cli.methods import Chunk

    chunk = Chunk(rig, animator.poses(np.arange(frames)), np.arange(frames))
    skin = chunk.skin.tolist()
    weights = [[(j, w) for j, w in enumerate(row) if w > 0] for row in rig.weights.tolist()]
    rest = rig.rest.tolist()
    t = time.perf_counter()
    for f in range(frames):
        s = skin[f]
        for (x, y), ws in zip(rest, weights, strict=True):
            px = py = 0.0
            for j, w in ws:
                m = s[j]
                px += w * (m[0][0] * x + m[0][1] * y + m[0][2])
                py += w * (m[1][0] * x + m[1][1] * y + m[1][2])
    return rig.n * frames / (time.perf_counter() - t)


def copy_rate():
    """numpy copy bandwidth, as float64 (x, y) vertex-frames/s (16 bytes each)."""
    a = np.random.default_rng(0).random(1 << 24)
    b = np.empty_like(a)
    best = np.inf
    for _ in range(5):
        t = time.perf_counter()
        np.copyto(b, a)
        best = min(best, time.perf_counter() - t)
    return a.nbytes / best / 16


def two_process_ceiling(repeats=3):
    """The machine's own limit on 2 jobs: the speed-up of two CPU-bound Python
    processes at once over one alone (1 on a single core, 2 on two idle ones)."""
    code = "s = 0\nfor i in range(6_000_000): s += i"

    def run(k):
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(k)]
        for proc in procs:
            proc.wait()
        return time.perf_counter() - t

    return max(2 * run(1) / run(2) for _ in range(repeats))


def write_rig_files(folder, n, bones, frames):
    """A strip rig, its ``frames``-frame animation and a one-frame one (the
    start-up run of an outside timing), as JSON files: their paths."""
    rig = folder / f"rig-{n}-{bones}.json"
    anim = folder / f"anim-{bones}-{frames}.json"
    one = folder / f"anim-{bones}-1.json"
    rig.write_text(json.dumps(strip_rig(n, bones)))
    anim.write_text(json.dumps(strip_anim(bones, frames)))
    one.write_text(json.dumps(strip_anim(bones, 1)))
    return rig, anim, one


def write_crowd_files(folder, n, bones, frames, seed):
    """The same for a crowd rig (bench/rigs_unseen.py). Its one-frame
    animation is the long one's first frame: every channel keeps its first key
    (at t = 0) and the duration is 0. ``crowd_anim(bones, 1)`` would not load:
    its translation keys would all fall at t = 0."""
    rig = folder / f"crowd-rig-{n}-{bones}-{seed}.json"
    anim = folder / f"crowd-anim-{bones}-{frames}-{seed}.json"
    one = folder / f"crowd-anim-{bones}-1-{seed}.json"
    long = crowd_anim(bones, frames, seed=seed)
    first = {
        **long,
        "duration": 0.0,
        "tracks": {
            bone: {channel: keys[:1] for channel, keys in track.items()}
            for bone, track in long["tracks"].items()
        },
    }
    rig.write_text(json.dumps(crowd_rig(n, bones, seed=seed)))
    anim.write_text(json.dumps(long))
    one.write_text(json.dumps(first))
    return rig, anim, one


def peak_rss_mb(args):
    """Run ``ccm deform args`` in a child; its peak RSS in MB and the seconds it took.

    Measured by GNU time where there is one: a child forked from this process
    would count this process's own pages in its peak (Linux carries the
    high-water mark across exec), so getrusage of children is the fallback only.
    """
    code = "import sys; from ccm_cli.cli import main; sys.argv = ['ccm'] + sys.argv[1:]; main()"
    command = [sys.executable, "-c", code, *args]
    gnu_time = Path("/usr/bin/time")
    t = time.perf_counter()
    if gnu_time.exists():
        done = subprocess.run(
            [str(gnu_time), "-f", "ccm-peak-kb %M", *command],
            check=True,
            stderr=subprocess.PIPE,
            text=True,
        )
        elapsed = time.perf_counter() - t
        line = [x for x in done.stderr.splitlines() if x.startswith("ccm-peak-kb ")][-1]
        return int(line.split()[1]) / 1024, elapsed
    subprocess.run(command, check=True, stderr=subprocess.DEVNULL)
    elapsed = time.perf_counter() - t
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, elapsed


def best_interleaved(runs, repeats):
    """Best seconds of each of ``runs`` (callables returning the seconds they
    took) over ``repeats`` rounds of one run each in turn, not all of one run
    then all of the next: a slow spell of the shared machine then falls on
    every run alike, so differences and ratios of the bests keep their sign."""
    best = [np.inf] * len(runs)
    for _ in range(repeats):
        for i, run in enumerate(runs):
            best[i] = min(best[i], run())
    return best


def writer_seconds(rig_path, anim_path, fmt, jobs, frames):
    """Seconds of pass two alone (the scan before it untimed) writing ``fmt``
    with ``jobs`` workers, pool start included."""
    job = runs.Job(
        str(rig_path), str(anim_path), pipeline.parse_specs(["lbs"]), warn=lambda m: None
    )
    with tempfile.TemporaryDirectory() as out:
        options = runs.Options(Path(out), formats=(fmt,), frames=f"0:{frames}", jobs=jobs)
        run = runs.Run(job, options, command="deform")
        run.views = run._check()  # pass one, untimed
        t = time.perf_counter()
        run._write(None)
        return time.perf_counter() - t


CLI = "import sys; from ccm_cli.cli import main; sys.argv = ['ccm'] + sys.argv[1:]; main()"


def cli_time(args, out=None):
    """Wall-clock seconds of ``ccm args`` in a fresh process. ``out``, the
    run's output folder, is deleted first (untimed): every run writes into an
    empty folder, none overwrites or checks the files of the one before."""
    if out is not None:
        shutil.rmtree(out, ignore_errors=True)
    command = [sys.executable, "-c", CLI, *map(str, args)]
    t = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def cli_seconds(commands, repeats, out=None):
    """Best seconds of each of ``commands`` (``ccm`` argument lists), interleaved."""
    return best_interleaved([partial(cli_time, args, out) for args in commands], repeats)


def per_second(count, seconds):
    """``count`` / ``seconds``, where ``seconds`` is a long run minus a short
    one: nan when that is not above zero (the work lost in start-up noise),
    never a negative rate."""
    return count / seconds if seconds > 0 else np.nan


def outside_cells(vf, long, short):
    """Start-up seconds, the difference and M vertex-frames/s of a long run of
    ``vf`` more vertex-frames than its one-frame run."""
    return [f"{short:.2f}", f"{long - short:.3f}", f"{per_second(vf, long - short) / 1e6:,.1f}"]


def outside_rates(folder, files, n, frames, repeats, deform=True, methods=METHODS):
    """Vertex-frames/s of the command line on ``files`` (rig, ``frames``-frame
    animation, one-frame animation; ``n`` vertices), timed from outside: the
    long run minus the same run over one frame (start-up: Python, imports,
    loading and checking the rig, building the method), each the best of
    ``repeats``, the two alternated. Two runs per method of ``methods``: ``ccm validate
    --methods`` (every frame evaluated and checked, nothing written) and, with
    ``deform``, ``ccm deform --format npy`` (also written and hashed)."""
    rig, anim, one = files
    # The npy runs write to tmpfs where there is one: the disk is not ccm's.
    shm = Path("/dev/shm")
    out = (shm if shm.is_dir() and os.access(shm, os.W_OK) else folder) / f"ccm-bench-{os.getpid()}"
    vf = n * (frames - 1)
    rows = []
    for spec in methods:
        long, short = cli_seconds(
            [["validate", rig, a, "--methods", spec] for a in (anim, one)], repeats
        )
        row = [spec, *outside_cells(vf, long, short)]
        if deform:
            commands = [
                ["deform", rig, a, "-o", out, "--method", spec, "--format", "npy"]
                for a in (anim, one)
            ]
            validate = long - short
            long, short = cli_seconds(commands, repeats, out)
            shutil.rmtree(out, ignore_errors=True)
            row += outside_cells(vf, long, short)
            both = validate > 0 and long > short  # else lost in start-up noise
            row.append(f"{validate / (long - short):.2f}x" if both else "-")
        else:
            row += ["-"] * 4
        rows.append(row)
    return rows


OUTSIDE_HEADER = [
    "method",
    "start-up s",
    "validate s",
    "M vf/s",
    "start-up s",
    "deform npy s",
    "M vf/s",
    "npy / validate (>= 0.8x)",
]


def outside_writers(folder, files, frames, jobs, repeats):
    """Frames/s of ``ccm deform --method lbs --format F --jobs J`` per format,
    J = 1 and ``jobs``, timed from outside: the ``frames``-frame run minus the
    same command on one frame, each the best of ``repeats``, all four runs of
    a format alternated. The difference holds what a run pays per frame: the
    checking pass, drawing, and (N jobs) starting the pool, which a one-frame
    run never starts."""
    rig, anim, one = files
    out = folder / "frames"
    rows = []
    for fmt in ("png", "svg", "csv"):
        commands = [
            ["deform", rig, a, "-o", out, "--method", "lbs", "--format", fmt, "--jobs", j]
            for j in (1, jobs)
            for a in (anim, one)
        ]
        long1, short1, long_n, short_n = cli_seconds(commands, repeats, out)
        one_job = per_second(frames - 1, long1 - short1)
        n_jobs = per_second(frames - 1, long_n - short_n)
        rows.append(
            [
                fmt,
                f"{short1:.2f}",
                f"{one_job:,.0f}",
                f"{short_n:.2f}",
                f"{n_jobs:,.0f}",
                f"{n_jobs / one_job:.2f}x",
            ]
        )
    return rows


# -- ccm batch ---------------------------------------------------------------------

#: A LocalCluster of ``workers`` processes on 127.0.0.1, in a child process
#: (its threads stay out of this one); prints its address, ends on stdin's EOF.
CLUSTER = """
import json, sys
from distributed import Client, LocalCluster
if __name__ == "__main__":
    cluster = LocalCluster(n_workers=int(sys.argv[1]), threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0", protocol="tcp")
    Client(cluster).wait_for_workers(int(sys.argv[1]))
    print(json.dumps({"address": cluster.scheduler_address}), flush=True)
    sys.stdin.read()
    cluster.close()
"""


def batch_library(folder, frames):
    """3 strip rigs (500, 1,000 and 2,000 vertices, 16 bones) × 2 animations
    (``frames`` and half as many), one method: 6 deform jobs of PNG and CSV
    frames at 256 px. Returns the jobs file, each job's (rig, anim) and the
    frames of the whole batch."""
    rigs, anims = folder / "rigs", folder / "anims"
    rigs.mkdir(parents=True)
    anims.mkdir()
    for n in (500, 1000, 2000):
        (rigs / f"strip{n}.rig.json").write_text(json.dumps(strip_rig(n, 16)))
    for name, count in (("long", frames), ("short", frames // 2)):
        (anims / f"{name}.anim.json").write_text(json.dumps(strip_anim(16, count)))
    jobs = folder / "jobs.toml"
    jobs.write_text(
        'rigs = "rigs/*.rig.json"\nanimations = "anims/*.anim.json"\n'
        'methods = ["ccm"]\nformats = ["png", "csv"]\nsize = 256\n'
    )
    pairs = [(r, a) for r in sorted(rigs.iterdir()) for a in sorted(anims.iterdir())]
    return jobs, pairs, 3 * (frames + frames // 2)


def start_cluster(folder, workers):
    """A LocalCluster child process and its address (None without distributed)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return None, None
    script = folder / "cluster.py"
    script.write_text(CLUSTER)
    process = subprocess.Popen(
        [sys.executable, str(script), str(workers)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=folder,
    )
    return process, json.loads(process.stdout.readline())["address"]


def batch_rates(folder, frames, jobs_n, repeats):
    """Frames/s over the whole batch: ``ccm batch`` on the local pool with 1
    and ``jobs_n`` workers and on a LocalCluster of ``jobs_n`` workers,
    against the same jobs as separate ``ccm deform`` processes (one after
    another, each with its default --jobs), all from outside, each the best
    of ``repeats``, interleaved; start-up included (it is what a user waits)."""
    jobs, pairs, total = batch_library(folder / "library", frames)
    out = folder / "batch-out"

    def separate():
        seconds = 0.0
        for rig, anim in pairs:
            args = ["deform", rig, anim, "-o", out, "--method", "ccm", "--format", "png,csv"]
            seconds += cli_time([*args, "--size", 256], out)
        return seconds

    runs = {
        "separate `ccm deform` processes": separate,
        "ccm batch, local, 1 worker": partial(
            cli_time, ["batch", jobs, "-o", out, "--workers", 1], out
        ),
        f"ccm batch, local, {jobs_n} workers": partial(
            cli_time, ["batch", jobs, "-o", out, "--workers", jobs_n], out
        ),
    }
    cluster, address = start_cluster(folder, jobs_n)
    if cluster is not None:
        runs[f"ccm batch, LocalCluster of {jobs_n} workers"] = partial(
            cli_time, ["batch", jobs, "-o", out, "--scheduler", address], out
        )
    try:
        best = best_interleaved(list(runs.values()), repeats)
    finally:
        if cluster is not None:
            cluster.stdin.close()
            cluster.wait(60)
    base = best[0]
    rows = [
        [label, f"{seconds:.1f}", f"{total / seconds:,.1f}", f"{base / seconds:.2f}x"]
        for label, seconds in zip(runs, best, strict=True)
    ]
    return rows, total, len(pairs)


def print_batch(tmp, quick, jobs_n):
    frames = 60 if quick else 240
    repeats = 1 if quick else 2
    rows, total, count = batch_rates(tmp, frames, jobs_n, repeats)
    print(
        f"ccm batch, from outside: {count} deform jobs (3 strip rigs of 500 to 2,000 vertices "
        f"× 2 animations, ccm, PNG 256 px + CSV), {total:,} frames, start-up included, "
        f"best of {repeats}, interleaved"
    )
    table(rows, ["run", "seconds", "frames/s", "vs separate"])


def table(rows, header):
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))
    print(line)
    print("-" * len(line))
    for r in rows:
        print("  ".join(str(c).rjust(w) for c, w in zip(r, widths, strict=True)))
    print()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes, one pass each")
    ap.add_argument("--jobs", type=int, default=default_jobs(), help="N for the N-jobs column")
    ap.add_argument("--batch", action="store_true", help="only the ccm batch section")
    args = ap.parse_args(argv)
    quick = args.quick
    if args.batch:
        with tempfile.TemporaryDirectory() as tmp:
            print_batch(Path(tmp), quick, args.jobs)
        return
    repeats = 1 if quick else 3
    frames = 200 if quick else 1000
    sizes = (
        [(1000, 16), (10_000, 16), (10_000, 64)]
        if quick
        else [
            (1000, 16),
            (10_000, 16),
            (20_000, 32),
            (10_000, 64),
            (100_000, 16),
            (100_000, 64),
        ]
    )

    blas_env = {k: v for k, v in os.environ.items() if k.startswith("OPENBLAS")}
    print(
        f"ccm bench: {os.cpu_count()} cores, numpy {np.__version__}, float64, "
        f"render workers by {start_method()}, OPENBLAS env: {blas_env or 'none'}"
    )
    copy = copy_rate()
    small, small_anim = build(1000, 16, 10)
    loop = python_loop_rate(small, small_anim)
    print(
        f"numpy copy bound: {copy / 1e6:,.0f} M vertex-frames/s; "
        f"per-vertex Python loop (LBS): {loop / 1e6:.2f} M vertex-frames/s\n"
    )

    # The targets of issue #19, each beside its baseline measured in this run.
    n, bones, f = (5_000, 32, 200) if quick else (20_000, 32, 1000)
    rig, animator = build(n, bones, f)
    built = [pipeline.parse_spec(m).build(rig) for m in METHODS]
    engine = interleaved_rates(rig, animator, [*built, BlockSparseLBS(rig)], repeats)
    lbs_rate = engine[0]
    print(
        f"targets in process, strip rig, {n:,} vertices, {bones} bones, {f} frames "
        f"(best of {repeats}, all interleaved):"
    )
    rows = [
        [
            "lbs vs block-sparse numpy LBS",
            f"{engine[0] / 1e6:,.1f} / {engine[4] / 1e6:,.1f}",
            f"{engine[0] / engine[4]:.2f}x",
            ">= 1.0x (and >= 250 M vf/s)",
        ]
    ]
    for i, (spec, goal) in enumerate(zip(METHODS[1:], ("0.8x", "0.5x", "0.5x"), strict=True)):
        rows.append(
            [
                f"{spec} vs lbs",
                f"{engine[i + 1] / 1e6:,.1f} / {lbs_rate / 1e6:,.1f}",
                f"{engine[i + 1] / lbs_rate:.2f}x",
                f">= {goal}",
            ]
        )
    sweep_n, sweep_f = (5_000, 200) if quick else (20_000, 400)
    for spec in METHODS:
        per = []
        for b in (8, 128):
            rig_b, anim_b = build(sweep_n, b, sweep_f)
            method = pipeline.parse_spec(spec).build(rig_b)
            per.append(1e9 / method_rate(rig_b, anim_b, method, repeats))
        rows.append(
            [
                f"{spec}: ns/vf at 128 bones vs 8",
                f"{per[1]:.1f} / {per[0]:.1f}",
                f"{per[1] / per[0]:.2f}x",
                "<= 1.3x",
            ]
        )
    start = startup_seconds(5)
    rows.append(["start-up: ccm validate samples/cylinder", f"{start:.3f} s", "", "<= 0.25 s"])
    table(rows, ["target", "measured / baseline (M vf/s)", "ratio", "goal"])

    rows = []
    rates = {}
    for n, bones in sizes:
        f = frames if n <= 20_000 else frames // 5
        rig, animator = build(n, bones, f)
        for spec in METHODS:
            rate = engine_rate(rig, animator, spec, repeats)
            rates[(n, bones, f, spec)] = rate
            rows.append(
                [
                    f"{n:,}",
                    bones,
                    f,
                    spec,
                    f"{rate / 1e6:,.1f}",
                    f"{rate / loop:,.0f}x",
                    f"{rate / copy:.2f}",
                    f"{1e9 / rate:.1f}",
                ]
            )
    print(
        f"engine in-process, strip rigs (bench/rigs.py): vertex-frames/s of each method, "
        f"best of {repeats} full passes after an untimed one"
    )
    table(rows, ["vertices", "bones", "frames", "method", "M vf/s", "vs loop", "vs copy", "ns/vf"])

    # Pose-space scope and interpolation: per_cluster (8 clusters, 8 pose
    # spaces of one rotation each) against one global space.
    n, bones, f = (5_000, 16, 200) if quick else (20_000, 32, 1000)
    rig, animator = build(n, bones, f)
    measured = pose_space_rates(rig, animator, POSE_SPACE_SPECS, repeats)
    by_spec = dict(zip(POSE_SPACE_SPECS, measured, strict=True))
    rows = []
    for spec, rate in by_spec.items():
        method = spec.split(":")[0]
        scopes = len(pipeline.parse_spec(spec).build(rig).pose_weights.scopes)
        glob = by_spec[f"{method}:pose_space=global"]
        rows.append(
            [spec, scopes, f"{rate / 1e6:,.1f}", f"{1e9 / rate:.1f}", f"{glob / rate:.2f}x"]
        )
    print(
        f"pose-space options, strip rig, {n:,} vertices, {bones} bones, {f} frames: "
        f"M vertex-frames/s, best of {repeats} interleaved passes after an untimed one; "
        "time against the method's pose_space=global"
    )
    table(rows, ["spec", "pose spaces", "M vf/s", "ns/vf", "time / global"])

    # Rigs the engine was not tuned on: crowds of parts on a branching bone
    # tree, weights reaching bones of other branches (bench/rigs_unseen.py).
    rows = []
    n, bones, f = (5_000, 16, 200) if quick else (20_000, 32, 1000)
    for seed in (0, 1, 2):
        rig, animator = build_crowd(n, bones, f, seed)
        parts = len(rig.parts)
        row = [seed, parts, f"{rig.n:,}", bones, f]
        for spec in CROWD_METHODS:
            row.append(f"{engine_rate(rig, animator, spec, repeats) / 1e6:,.1f}")
        rows.append(row)
    print(
        "engine in-process, crowd rigs (bench/rigs_unseen.py): M vertex-frames/s, "
        f"best of {repeats} full passes after an untimed one"
    )
    table(rows, ["seed", "parts", "vertices", "bones", "frames", *CROWD_METHODS])

    # Growth: time per frame against frames, vertices and bones (one at a time).
    # Linear in frames and vertices: constant ns per vertex-frame; the GEMM of
    # LBS grows with the bones that weigh, the rest of the work does not.
    rows = []
    base_n, base_b = (5_000, 16) if quick else (10_000, 16)
    grid = [(base_n, base_b, f) for f in (frames // 2, frames, 2 * frames)]
    grid += [(n, base_b, frames) for n in (base_n // 2, 2 * base_n)]
    grid += [(base_n, b, frames) for b in (2 * base_b, 4 * base_b)]
    for n, bones, f in grid:
        rig, animator = build(n, bones, f)
        for spec in METHODS:
            rate = engine_rate(rig, animator, spec, repeats)
            t = rig.n * f / rate
            rows.append(
                [
                    f"{n:,}",
                    bones,
                    f,
                    spec,
                    f"{t * 1e3:.0f}",
                    f"{t / f * 1e6:.0f}",
                    f"{1e9 / rate:.1f}",
                ]
            )
    print(
        f"engine in-process, cost against frames, vertices and bones, best of {repeats} "
        "(linear: constant ns/vf down each group)"
    )
    table(rows, ["vertices", "bones", "frames", "method", "total ms", "us/frame", "ns/vf"])

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        n, bones, f = (5_000, 16, 200) if quick else (20_000, 32, 1000)
        outside_repeats = 1 if quick else 5  # a difference of two runs: noisier
        how = (
            f"{n:,} vertices, {bones} bones, {f} frames, minus the same run on one frame "
            f"(each best of {outside_repeats}, the two alternated)"
        )
        rows = outside_rates(tmp, write_rig_files(tmp, n, bones, f), n, f, outside_repeats)
        print(
            f"from outside, strip rig: the command line on {how}; "
            "validate = evaluated and checked, deform = also written to npy"
        )
        table(rows, OUTSIDE_HEADER)

        # The same on rigs the engine was not tuned on; deform on the first only.
        rows = []
        for seed in (0, 1, 2):
            files = write_crowd_files(tmp, n, bones, f, seed)
            crowd = outside_rates(
                tmp, files, n, f, outside_repeats, deform=seed == 0, methods=CROWD_METHODS
            )
            for row in crowd:
                rows.append([f"crowd {seed}", *row])
        print(f"from outside, crowd rigs (bench/rigs_unseen.py, seed 0 to 2): {how}")
        table(rows, ["rig", *OUTSIDE_HEADER])

        big_frames = 1000 if quick else 5000
        rig_path, anim_path, _ = write_rig_files(tmp, 20_000, 32, big_frames)
        out = tmp / "npy-out"
        rss, elapsed = peak_rss_mb(
            [
                "deform",
                str(rig_path),
                str(anim_path),
                "-o",
                str(out),
                "--method",
                "ccm",
                "--format",
                "npy",
            ]
        )
        size = (out / "ccm" / "vertices.npy").stat().st_size / 1e6
        print(
            f"npy run, 20,000 vertices x {big_frames} frames (ccm, {size:,.0f} MB written, "
            f"scan + write): peak RSS {rss:,.0f} MB, {elapsed:.1f} s\n"
        )

        render_frames = 96 if quick else 240
        writer_repeats = 1 if quick else 3
        strip = write_rig_files(tmp, 1000, 16, render_frames)
        rows = []
        for fmt in ("png", "svg", "csv"):
            runs = [
                partial(writer_seconds, strip[0], strip[1], fmt, jobs, render_frames)
                for jobs in (1, args.jobs)
            ]
            one, many = (render_frames / t for t in best_interleaved(runs, writer_repeats))
            rows.append([fmt, f"{one:,.0f}", f"{many:,.0f}", f"{many / one:.2f}x"])
        # The same for PNG with one core held busy by a spinning process.
        with Spinner():
            runs = [
                partial(writer_seconds, strip[0], strip[1], "png", jobs, render_frames)
                for jobs in (1, args.jobs)
            ]
            one, many = (render_frames / t for t in best_interleaved(runs, writer_repeats))
        rows.append(["png, a core busy", f"{one:,.0f}", f"{many:,.0f}", f"{many / one:.2f}x"])
        print(
            f"frame writers in-process, strip rig, 1,000 vertices, 512 px, {render_frames} frames: "
            f"pass two alone, pool start included (best of {writer_repeats}, 1 and "
            f"{args.jobs} jobs alternated)"
        )
        table(rows, ["format", "frames/s 1 job", f"frames/s {args.jobs} jobs", "speed-up"])

        # The same from outside, on the strip and on a crowd rig of as many vertices.
        for label, files in (
            ("strip rig", strip),
            ("crowd rig (seed 0)", write_crowd_files(tmp, 1000, 16, render_frames, 0)),
        ):
            rows = outside_writers(tmp, files, render_frames, args.jobs, writer_repeats)
            print(
                f"frame writers from outside, {label}, 1,000 vertices, 512 px: "
                f"`ccm deform --method lbs --format F --jobs J` on {render_frames} frames "
                f"minus the same on one frame: {render_frames - 1} frames / the difference "
                f"(each best of {writer_repeats}, all four runs alternated)"
            )
            table(
                rows,
                [
                    "format",
                    "start-up s 1 job",
                    "frames/s 1 job",
                    f"start-up s {args.jobs} jobs",
                    f"frames/s {args.jobs} jobs",
                    "speed-up",
                ],
            )
        print(
            "the machine's own ceiling for 2 jobs (two CPU-bound processes at once "
            f"against one alone, best of 3): {two_process_ceiling():.2f}x\n"
        )
        print_batch(tmp, quick, args.jobs)


if __name__ == "__main__":
    main()
