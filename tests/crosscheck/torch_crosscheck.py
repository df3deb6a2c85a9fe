#!/usr/bin/python3
"""Cross-check of navlab's networks against PyTorch.

    /usr/bin/python3 tests/crosscheck/torch_crosscheck.py [--navlab build/bin/navlab]
                     [--peer ../shared/bench/dtqn_torch.py] [--work NEW_DIR]

1. Runs a short navlab trial of `dtqn` (the paper's network, with QKV biases
   and L = 75 so that it has exactly the PyTorch peer's parameters) and of
   `drqn` (GRU 128), then `navlab eval` on each: trace.csv holds, for every
   step, the observation the agent saw and the Q-values navlab computed.
2. Builds the peer's PyTorch modules (DTQN, DRQN_GRU from
   ../shared/bench/dtqn_torch.py), loads navlab's model.safetensors into them
   (every parameter's name and shape must match), and recomputes the
   Q-values of every step from the same observations: the transformer over
   the episode's window so far (the context is cleared at reset), the GRU
   step by step from a zero state.
3. Prints the largest absolute and relative difference and fails above
   1e-4 (float32; the two use different summation orders).

Needs python3-torch and python3-numpy (scripts/dev.sh crosscheck installs them).
"""
import argparse
import csv
import importlib.util
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "scripts"))


def load_peer(path):
    # the peer parses its command line and sets thread counts at import
    saved = sys.argv
    sys.argv = [path, "--threads", "1"]
    spec = importlib.util.spec_from_file_location("dtqn_torch", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.argv = saved
    return mod


EXPERIMENT = """
[experiment]
name = "crosscheck"
seeds = [3]
episodes = 2

[env]
plugin = "circular_mwm"
max_steps = 120

[encoder]
plugin = "sightlines_raw"

[[variant]]
name = "dtqn"
[variant.agent]
plugin = "dtqn"
preset = "paper-code"
qkv_bias = true
context_length = 75
min_replay = 100
train_every = 4
clear_context_on_reset = true

[[variant]]
name = "drqn"
[variant.agent]
plugin = "drqn"
preset = "paper-code"
min_replay = 100
train_every = 4
clear_context_on_reset = true
"""


def read_trace(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    qcols = [k for k in rows[0] if k.startswith("q_")]
    ocols = [k for k in rows[0] if k.startswith("obs_")]
    episodes = {}
    for r in rows:
        episodes.setdefault(int(r["episode"]), []).append(
            ([float(r[k]) for k in ocols], [float(r[k]) for k in qcols]))
    return episodes


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--navlab", default=os.path.join(ROOT, "build", "bin", "navlab"))
    ap.add_argument("--peer", default=os.path.join(ROOT, "..", "shared", "bench", "dtqn_torch.py"))
    ap.add_argument("--work", default=None,
                    help="a new folder for the runs (default: a new temporary folder)")
    ap.add_argument("--tolerance", type=float, default=1e-4)
    args = ap.parse_args()

    import torch
    import safetensors_torch

    peer = load_peer(args.peer)
    if args.work is None:
        args.work = tempfile.mkdtemp(prefix="navlab_crosscheck_")
    elif os.path.exists(args.work):
        sys.exit(f"torch_crosscheck: --work {args.work} exists; give a new folder")
    else:
        os.makedirs(args.work)
    print(f"torch_crosscheck: runs in {args.work}")
    exp = os.path.join(args.work, "crosscheck.toml")
    with open(exp, "w") as f:
        f.write(EXPERIMENT)
    out = os.path.join(args.work, "run")
    subprocess.run([args.navlab, "run", exp, "--out", out, "--overwrite", "--quiet", "--no-report"],
                   check=True)
    worst = 0.0
    for name, make in (("dtqn", lambda: peer.DTQN()), ("drqn", lambda: peer.DRQN_GRU())):
        trial = os.path.join(out, name, "seed_3")
        subprocess.run([args.navlab, "eval", trial, "--episodes", "2", "--overwrite"],
                       check=True, stdout=subprocess.DEVNULL)
        net = make()
        state = safetensors_torch.load_torch(os.path.join(trial, "model.safetensors"))
        # every parameter must come from navlab; buffers (the peer's causal
        # mask) stay the module's own
        params = dict(net.named_parameters())
        missing = sorted(set(params) - set(state))
        unknown = sorted(set(state) - set(net.state_dict()))
        if missing or unknown:
            sys.exit(f"torch_crosscheck: {name}: missing {missing}, unknown {unknown}")
        full = net.state_dict()
        full.update(state)
        net.load_state_dict(full, strict=True)
        net.eval()
        n, max_abs, max_ref = 0, 0.0, 0.0
        with torch.no_grad():
            for ep, steps in read_trace(os.path.join(trial, "eval", "trace.csv")).items():
                obs = torch.tensor([o for o, _ in steps], dtype=torch.float32)
                ref = torch.tensor([q for _, q in steps], dtype=torch.float32)
                if name == "dtqn":
                    got = torch.stack([net(obs[max(0, t - 74):t + 1].unsqueeze(0))[0, -1]
                                       for t in range(len(steps))])
                else:
                    q, _ = net(obs.unsqueeze(0))
                    got = q[0]
                max_abs = max(max_abs, float((got - ref).abs().max()))
                max_ref = max(max_ref, float(ref.abs().max()))
                n += len(steps)
        rel = max_abs / max(max_ref, 1e-12)
        worst = max(worst, rel)
        print(f"{name}: {n} steps, max |q_torch - q_navlab| = {max_abs:.3g} "
              f"(max |q| {max_ref:.3g}, relative {rel:.3g})")
    if worst > args.tolerance:
        sys.exit(f"torch_crosscheck: relative difference {worst:.3g} exceeds {args.tolerance}")
    print("torch_crosscheck: passed")


if __name__ == "__main__":
    main()
