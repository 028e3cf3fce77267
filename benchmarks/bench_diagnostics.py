"""Diagnostics benchmarks: batched MC-dropout throughput, and the paper reproduction (section 4.1).

Usage::

    .venv/bin/python benchmarks/bench_diagnostics.py                 # MC-dropout throughput only
    .venv/bin/python benchmarks/bench_diagnostics.py --paper          # + train on paper-train, test on paper-test
    .venv/bin/python benchmarks/bench_diagnostics.py --paper --train T.npz --test S.npz
    .venv/bin/python benchmarks/bench_diagnostics.py --features       # + FFT vs envelope-order feature cost

Throughput: ``K = 100`` passes over ``N`` standardised inputs of the default feature length (2 x 2000
bins) with the production path (embedding computed once, replicated ``K`` times before dropout)
against two baselines run in the same process: a Python loop over ``K`` full forward passes, and
replicating the input ``K`` times through the whole network. Ratios are machine-independent; the
absolute samples/s depend on the machine and its load.

Features: windows/s of the paper's FFT features against the envelope-order features (fast
kurtogram, squared-envelope spectrum in shaft orders) on the same 1 s, 20 kHz two-axis windows.

Paper reproduction: simulates ``paper-train`` (seed 1) and ``paper-test`` (seed 2) unless files are
given, trains with the default :class:`~diagnostics.train.TrainConfig` on ``--threads`` torch threads
and prints the training wall time, the test confusion matrix, per-class recall, NLL/Brier/ECE and
the posteriors of the outer-race samples by defect position.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from diagnostics.model import Table2CNN
from diagnostics.uncertainty import mc_dropout_samples


def _rate(fn, n: int, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def bench_mc(n: int = 2000, k: int = 100, n_bins: int = 2000, n_baseline: int = 100) -> None:
    torch.manual_seed(0)
    net = Table2CNN().eval()
    x = np.random.default_rng(0).normal(size=(n, 2, n_bins)).astype(np.float32)
    xb = x[:n_baseline]

    def loop():
        net.eval()
        net.dropout.train()
        with torch.no_grad():
            t = torch.as_tensor(xb)
            out = [torch.softmax(net(t), 1) for _ in range(k)]
        net.eval()
        return out

    fast = _rate(lambda: mc_dropout_samples(net, x, k=k), n)
    rep = _rate(lambda: mc_dropout_samples(net, xb, k=k, replicate="input"), n_baseline, repeat=1)
    slow = _rate(loop, n_baseline, repeat=1)
    print(f"MC dropout K={k}, input 2 x {n_bins} bins, torch threads {torch.get_num_threads()}")
    print(f"  batched (embedding replicated): {fast:10.0f} samples/s  (N = {n})")
    print(f"  replicate input through net:   {rep:10.1f} samples/s  (N = {n_baseline})  ratio {fast / rep:7.1f}x")
    print(f"  Python loop over K passes:     {slow:10.1f} samples/s  (N = {n_baseline})  ratio {fast / slow:7.1f}x")
    print(f"  target >= 2000 samples/s: {'met' if fast >= 2000 else 'NOT met'}")


def bench_features(n: int = 200) -> None:
    from diagnostics.features import FeatureSpec, envelope_order_spectra, spectra

    x = np.random.default_rng(0).normal(size=(n, 2, 20000)).astype(np.float32)
    fft = FeatureSpec(20000.0, 20000)
    env = FeatureSpec(20000.0, 20000, kind="envelope-order")
    r_fft = _rate(lambda: spectra(x, fft), n)
    r_env = _rate(lambda: envelope_order_spectra(x, env, 20.0), n, repeat=1)
    print(f"features on {n} windows of 2 x 20000 samples: fft {r_fft:8.0f} windows/s, envelope-order "
          f"{r_env:8.1f} windows/s (ratio {r_fft / r_env:.1f}x)")


def bench_paper(train_path: str | None, test_path: str | None, threads: int, seed: int) -> None:
    from diagnostics.calibration import calibration_report
    from diagnostics.ingest import read_recordings
    from diagnostics.predict import predict_posterior
    from diagnostics.train import TrainConfig, fit

    if train_path is None or test_path is None:
        from simulator import simulate

        t0 = time.perf_counter()
        tr_bank, te_bank = simulate("paper-train", seed=1), simulate("paper-test", seed=2)
        print(f"simulated paper-train (seed 1) and paper-test (seed 2) in {time.perf_counter() - t0:.1f} s")
        import tempfile
        from pathlib import Path

        tmp = Path(tempfile.mkdtemp())
        train_path, test_path = str(tr_bank.write(tmp / "train.npz")), str(te_bank.write(tmp / "test.npz"))
    tr, te = read_recordings(train_path), read_recordings(test_path)
    t0 = time.perf_counter()
    tm = fit(tr, TrainConfig(seed=seed, n_threads=threads))
    wall = time.perf_counter() - t0
    m = tm.metrics
    print(f"training: {wall:.1f} s wall on {threads} thread(s) ({m['epochs_run']} epochs, best {m['best_epoch']}, "
          f"{m['train_wall_time_s']:.1f} s for the network), T = {tm.temperature:.3f}")
    for method in ("mc_dropout", "temperature", "deterministic"):
        post = predict_posterior(tm, te, method=method, k=100, seed=seed)
        r = calibration_report(post.probs, te.labels)
        rec = {c: round(v, 3) for c, v in r["recall"].items()}
        print(f"{method:>13}: accuracy {r['accuracy']:.3f}  recall {rec}  NLL {r['nll']:.3f}  "
              f"Brier {r['brier']:.3f}  ECE {r['ece']:.3f}")
        if method == "mc_dropout":
            print("  confusion (rows true H,O,I,B; columns predicted):", r["confusion"])
            o = np.flatnonzero(te.labels == 1)
            pos = te.meta["position_deg"].to_numpy()[o] if te.meta is not None else np.full(len(o), np.nan)
            for i, p in sorted(zip(o, pos, strict=True), key=lambda t: t[1]):
                print(f"    O at {p:7.1f} deg: P(H,O,I,B) = {np.round(post.probs[i], 3).tolist()}  "
                      f"MI {post.mutual_info[i]:.3f}  {'ok' if post.pred[i] == 1 else 'missed'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paper", action="store_true", help="also run the paper reproduction")
    ap.add_argument("--train", default=None, help="paper-train signal bank (default: simulate)")
    ap.add_argument("--test", default=None, help="paper-test signal bank (default: simulate)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for training (MC is timed on 1 and 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--features", action="store_true", help="also time the FFT and envelope-order features")
    args = ap.parse_args()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        bench_mc()
    torch.set_num_threads(args.threads)
    if args.features:
        bench_features()
    if args.paper:
        bench_paper(args.train, args.test, args.threads, args.seed)


if __name__ == "__main__":
    main()
