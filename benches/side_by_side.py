#!/usr/bin/env python3
"""Side by side in one run: `cat`, `vrft inspect`, `vrft tune` and the Python readers on the same
flight in every format vrft reads (docs/benchmarks.md, "Reading and tuning side by side").

1. Makes the files with `vrft sim --experiment prbs --duration D` (default 1000: 502,000
   samples) as canonical CSV, ULog, DataFlash, tlog and MCAP (zstd chunks, as `vrft sim`
   writes it), plus an uncompressed copy of the MCAP when the Python `mcap` package is there.
2. Runs, interleaved round by round (so a change in the machine's load touches every command
   alike): `cat FILE` (the page-cache limit), `vrft inspect FILE`, `vrft tune FILE` with the
   paper's reference models (`--inner 20,0.4 --outer 10,0.7`), with `--choose` also `vrft tune
   FILE` choosing them (the default tune; slow on long flights), and the Python reader of the format: pyulog (ULog), pymavlink's DataFlash
   reader, mavutil on the tlog, and mcap with mcap-ros2-support decoding every message. The
   Python readers are slow (0.3-25 MB/s), so they read a shorter flight made the same way
   (`--python-duration`, default 50 s); their figure is MB/s of that file.
   Each command is run `--warmup` times (default 1) right before its counted run, so the counted
   run finds the memory the one before it freed (and every tool is treated alike). The first of
   those runs is timed as well and shown as `first s`: a command started after another tool has
   run for a while. On a virtual machine that hands freed pages back to its host (this project's
   benchmark machine does) that first run pays for touching fresh memory again, about 1.4 ms per
   MB with huge pages; on a machine that does not, the two columns agree. `--warmup 0` counts
   the first run alone.
3. Prints one table: per file and command the median wall time and MB/s over the rounds (of the
   counted runs), the median wall of the first runs, and the ratios of vrft's MB/s to cat's and
   to the Python reader's.

Usage: python3 benches/side_by_side.py [--vrft target/release/vrft] [--dir /tmp/vrft-side]
       [--duration 1000] [--python-duration 50] [--rounds 3] [--warmup 1] [--choose] [--python PY]
PY is the interpreter with the Python packages (default: this one); without a package its
reader is skipped with a message. Install them outside the project, e.g.
`python3 -m venv /tmp/pyvenv && /tmp/pyvenv/bin/pip install pyulog pymavlink mcap
mcap-ros2-support zstandard`, then pass `--python /tmp/pyvenv/bin/python`.
Every file is made once per directory (delete the directory to remake them).
"""

import argparse
import os
import statistics
import subprocess
import sys
import time

FORMATS = ["csv", "ulg", "bin", "tlog", "mcap"]

PYTHON_READERS = {
    "ulg": ("pyulog", "from pyulog import ULog\nULog(PATH)\n"),
    "bin": (
        "pymavlink DataFlash",
        "from pymavlink import DFReader\n"
        "r = DFReader.DFReader_binary(PATH)\n"
        "while r.recv_msg() is not None:\n    pass\n",
    ),
    "tlog": (
        "mavutil tlog",
        "from pymavlink import mavutil\n"
        "m = mavutil.mavlink_connection(PATH)\n"
        "while m.recv_msg() is not None:\n    pass\n",
    ),
    "mcap": (
        "mcap + ros2 decoding",
        "from mcap.reader import make_reader\n"
        "from mcap_ros2.decoder import DecoderFactory\n"
        "with open(PATH, 'rb') as f:\n"
        "    for _ in make_reader(f, decoder_factories=[DecoderFactory()])"
        ".iter_decoded_messages():\n        pass\n",
    ),
}
PYTHON_READERS["mcap-raw"] = PYTHON_READERS["mcap"]

UNCOMPRESS = """
import sys
from mcap.reader import make_reader
from mcap.writer import Writer, CompressionType
src, dst = sys.argv[1], sys.argv[2]
with open(src, 'rb') as f, open(dst, 'wb') as o:
    r = make_reader(f)
    w = Writer(o, compression=CompressionType.NONE)
    w.start(profile=r.get_header().profile, library='side_by_side.py')
    schemas, channels = {}, {}
    for schema, channel, message in r.iter_messages(log_time_order=False):
        if schema is not None and schema.id not in schemas:
            schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
        if channel.id not in channels:
            channels[channel.id] = w.register_channel(
                channel.topic, channel.message_encoding,
                schemas.get(channel.schema_id, 0), channel.metadata)
        w.add_message(channels[channel.id], message.log_time, message.data,
                      message.publish_time, message.sequence)
    w.finish()
"""


def run(cmd):
    """Wall and CPU (user + system of the child) seconds of one run, or None on failure."""
    before = os.times()
    t0 = time.perf_counter()
    p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t0
    after = os.times()
    cpu = (after.children_user - before.children_user) + (
        after.children_system - before.children_system
    )
    if p.returncode != 0:
        msg = p.stderr.decode(errors="replace").strip().splitlines()
        print(f"  failed ({p.returncode}): {' '.join(cmd)}: {msg[-1] if msg else ''}")
        return None
    return wall, cpu


def make(vrft, path, duration, fmt):
    if os.path.exists(path):
        return
    subprocess.run(
        [vrft, "sim", "--experiment", "prbs", "--duration", str(duration), "-q",
         "--format", fmt, "-o", path],
        check=True,
    )


def have(python, module):
    return subprocess.run([python, "-c", f"import {module}"], capture_output=True).returncode == 0


def files(args):
    """Per format name: (the file vrft reads, the file Python reads)."""
    os.makedirs(args.dir, exist_ok=True)
    out = {}
    for fmt in FORMATS:
        big = os.path.join(args.dir, f"flight-{args.duration:g}.{fmt}")
        small = os.path.join(args.dir, f"flight-{args.python_duration:g}.{fmt}")
        make(args.vrft, big, args.duration, fmt)
        if fmt != "csv":
            make(args.vrft, small, args.python_duration, fmt)
        out[fmt] = (big, small)
    if have(args.python, "mcap"):
        raw = {}
        for k, src in zip(("big", "small"), out["mcap"]):
            dst = src.replace(".mcap", ".raw.mcap")
            if not os.path.exists(dst):
                subprocess.run([args.python, "-c", UNCOMPRESS, src, dst], check=True)
            raw[k] = dst
        out["mcap-raw"] = (raw["big"], raw["small"])
    else:
        print("skip: no Python `mcap` package, so no uncompressed MCAP copy")
    return out


def commands(args, name, big, small):
    tuned = os.path.join(args.dir, f"gains-{name}.json")
    tune = [args.vrft, "tune", big, "--mimo", "--format", "json", "-q", "--force", "-o", tuned]
    cmds = {
        "cat": (["cat", big], big),
        "vrft inspect": ([args.vrft, "inspect", big, "-q"], big),
        "vrft tune (given models)": (
            tune + ["--inner", "20,0.4", "--outer", "10,0.7", "--allow-unsafe"], big),
    }
    if args.choose:
        cmds["vrft tune (choosing)"] = (tune + ["--allow-unsafe"], big)
    reader = PYTHON_READERS.get(name)
    if reader:
        label, code = reader
        module = code.split()[1].split(".")[0]
        if have(args.python, module) and (name not in ("mcap", "mcap-raw") or have(args.python, "mcap_ros2")):
            cmds[f"python: {label}"] = (
                [args.python, "-c", code.replace("PATH", repr(small))], small)
        else:
            print(f"skip: {label} ({module} not importable by {args.python})")
    return cmds


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vrft", default="target/release/vrft")
    ap.add_argument("--dir", default="/tmp/vrft-side")
    ap.add_argument("--duration", type=float, default=1000)
    ap.add_argument("--python-duration", type=float, default=50)
    ap.add_argument("--choose", action="store_true")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--python", default=sys.executable)
    args = ap.parse_args()
    plan = {name: commands(args, name, *pair) for name, pair in files(args).items()}
    times = {(n, c): [] for n, cmds in plan.items() for c in cmds}
    first = {(n, c): [] for n, cmds in plan.items() for c in cmds}
    for r in range(args.rounds):
        print(f"round {r + 1} of {args.rounds}", flush=True)
        for name, cmds in plan.items():
            for label, (cmd, _) in cmds.items():
                runs = [run(cmd) for _ in range(args.warmup + 1)]
                if runs[0]:
                    first[(name, label)].append(runs[0][0])
                if runs[-1]:
                    times[(name, label)].append(runs[-1])
    print(f"\n{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; median of {args.rounds} rounds, "
          f"{args.warmup} warm-up run(s) before each counted run")
    print(f"{'file':<10} {'command':<28} {'MB':>7} {'wall s':>8} {'CPU s':>7} {'MB/s':>8} {'vs cat':>7} {'vs Python':>9} {'first s':>8}")
    for name, cmds in plan.items():
        rate = {}
        rows = []
        for label, (_, path) in cmds.items():
            t = times[(name, label)]
            if not t:
                continue
            mb = os.path.getsize(path) / 1e6
            wall = statistics.median(x[0] for x in t)
            cpu = statistics.median(x[1] for x in t)
            rate[label] = mb / wall
            cold = statistics.median(first[(name, label)]) if first[(name, label)] else float("nan")
            rows.append((label, mb, wall, cpu, cold))
        py = next((v for k, v in rate.items() if k.startswith("python")), None)
        for label, mb, wall, cpu, cold in rows:
            ratio = lambda base: (f"{rate[label] / base:.2f}x" if base and label.startswith("vrft") else "")
            print(f"{name:<10} {label:<28} {mb:>7.1f} {wall:>8.3f} {cpu:>7.2f} {rate[label]:>8.1f} "
                  f"{ratio(rate.get('cat')):>7} {ratio(py):>9} {cold:>8.3f}")


if __name__ == "__main__":
    main()
