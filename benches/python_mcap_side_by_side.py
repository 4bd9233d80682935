#!/usr/bin/env python3
"""Side-by-side reference for the MCAP reader benchmark (issue 4, item 8).

Times the Python `mcap` package's reader on the same files `examples/bench_mcap.rs` reads:

- `iter`: `make_reader(f).iter_messages()`, every message visited, payloads not decoded
  (what the Python reader itself costs; by default it yields in log-time order through the
  chunk and message indexes);
- `unordered`: the same with `log_time_order=False` (file order: the reader's cheapest way
  through every message);
- `ros2`: `make_reader(f, decoder_factories=[mcap_ros2.decoder.DecoderFactory()])
  .iter_decoded_messages()`, every CDR payload decoded to a Python object (the fair counterpart
  of vrft's read, which decodes what it uses), when `mcap-ros2-support` is installed.

Usage: python3 benches/python_mcap_side_by_side.py FILE.mcap [FILE.mcap ...]
       [--ros2-limit N]  (decode at most N messages per file in the `ros2` mode and scale;
                          default: all)
       [--modes iter,unordered,ros2]  (default: all three)

Prints one line per file and mode:
`python-mcap MODE FILE SIZE_MB MESSAGES WALL_S CPU_S MBPS_WALL MBPS_CPU`
(MB/s over the file's size). Without the `mcap` package it prints a `skip:` line and exits 0;
without `mcap-ros2-support` the `ros2` mode is skipped the same way. Install them outside the
project, e.g. `python3 -m venv /tmp/mcapvenv && /tmp/mcapvenv/bin/pip install mcap
mcap-ros2-support zstandard lz4`, then run the script with `/tmp/mcapvenv/bin/python`.
"""

import os
import sys
import time


def cpu_s():
    t = os.times()
    return t.user + t.system


def line(mode, path, size_mb, n, wall, cpu):
    print(
        f"python-mcap {mode} {path} {size_mb:.1f} {n} {wall:.3f} {cpu:.3f} "
        f"{size_mb / wall if wall > 0 else float('nan'):.1f} "
        f"{size_mb / cpu if cpu > 0 else float('nan'):.1f}",
        flush=True,
    )


def main(argv):
    limit = None
    modes = {"iter", "unordered", "ros2"}
    files = []
    it = iter(argv)
    for a in it:
        if a == "--ros2-limit":
            limit = int(next(it))
        elif a == "--modes":
            modes = set(next(it).split(","))
        else:
            files.append(a)
    if not files:
        print(__doc__)
        return 2
    try:
        from mcap.reader import make_reader
    except ImportError:
        print("skip: the Python `mcap` package is not installed (see this script's doc)")
        return 0
    try:
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        DecoderFactory = None
        print("skip: `mcap-ros2-support` is not installed: the ros2 decoding mode is skipped")
    for path in files:
        size_mb = os.path.getsize(path) / 1e6
        n = 0
        for mode, ordered in (("iter", True), ("unordered", False)):
            if mode not in modes:
                continue
            t, c = time.perf_counter(), cpu_s()
            n = 0
            with open(path, "rb") as f:
                reader = make_reader(f)
                for _schema, _channel, _message in reader.iter_messages(log_time_order=ordered):
                    n += 1
            line(mode, path, size_mb, n, time.perf_counter() - t, cpu_s() - c)
        if DecoderFactory is None or "ros2" not in modes:
            continue
        t, c = time.perf_counter(), cpu_s()
        k = 0
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _s, _c, _m, _decoded in reader.iter_decoded_messages():
                k += 1
                if limit is not None and k >= limit:
                    break
        wall, cpu = time.perf_counter() - t, cpu_s() - c
        if k < n and k > 0:
            # Scaled to the whole file (the messages are alike).
            wall, cpu = wall * n / k, cpu * n / k
            mode = f"ros2(scaled-from-{k})"
        elif limit is not None and k >= limit:
            mode = f"ros2(first-{k}-only)"
        else:
            mode = "ros2"
        line(mode, path, size_mb, n, wall, cpu)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
