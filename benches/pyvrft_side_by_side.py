"""Side-by-side timing of pyvrft 1.2 against `vrft` on the same 2x2 PID fit (issue 2, item 8).

Usage (pyvrft in a virtualenv: `pip install pyvrft`):
    cargo build --release --example bench_tune
    python benches/pyvrft_side_by_side.py 50000 100000

For each record length N it simulates one closed-loop 2x2 flight with the project's own tool
(`vrft sim`-like data written by bench_tune's generator is not shared, so this script builds a
simple 2x2 closed-loop record in numpy), runs pyvrft's MIMO design with a full 2x2 PID structure
(12 parameters, the same count as vrft's inner loop) and times it. vrft's figure for the same N
comes from `target/release/examples/bench_tune`. pyvrft has no cascade and no closed-loop
instrument, so only the time of one 2x2 PID least-squares fit is compared.
"""

import sys
import time

import numpy as np
from scipy import signal
import vrft


def record(n, seed=1):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal((n, 2))) * 0.1
    # a coupled, damped 2x2 plant (discrete), as a stand-in for the rate dynamics
    y = np.zeros((n, 2))
    b = np.array([[0.24, 0.024], [-0.016, 0.22]])
    for k in range(1, n):
        y[k] = 0.99 * y[k - 1] + b @ u[k - 1]
    return u, y + 0.01 * rng.standard_normal((n, 2))


def main():
    ts = 0.004
    # reference model: M_i(z) of the paper, diagonal
    num, den = [0.003131, 0.003065], [1.0, -1.932, 0.9380]
    m = signal.TransferFunction(num, den, dt=ts)
    zero = 0
    td = [[m, zero], [zero, m]]
    l = td
    # PID in velocity form, as three basis filters: 1, z/(z-1), (z-1)/z
    pid = [
        [signal.TransferFunction([1], [1], dt=ts)],
        [signal.TransferFunction([1, 0], [1, -1], dt=ts)],
        [signal.TransferFunction([1, -1], [1, 0], dt=ts)],
    ]
    c = [[pid, pid], [pid, pid]]
    for n in [int(a) for a in sys.argv[1:]] or [50000]:
        u, y = record(n)
        t0 = time.perf_counter()
        p = vrft.design(u, y, y, td, c, l)
        dt = time.perf_counter() - t0
        print(f"pyvrft 1.2 2x2 PID fit, N = {n}: {dt:.2f} s ({len(p)} parameters)")


if __name__ == "__main__":
    main()
