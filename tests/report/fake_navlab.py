#!/usr/bin/python3
"""A stand-in for `navlab eval ... --attention | --hidden` in the report's unit
tests: writes the files in the formats the real command writes
(docs/experiments.md: eval.toml, episodes.csv, trace.csv; attention.csv:
episode,step,layer,head,key_step,lag,weight; hidden.csv: episode,step,h0..).
FAKE_NAVLAB=old makes it answer as a navlab without the flags (exit 2)."""
import math
import os
import sys


def main(argv):
    if not argv or argv[0] != "eval":
        print("fake navlab: only eval", file=sys.stderr)
        return 2
    flag = next((a for a in argv if a in ("--attention", "--hidden")), None)
    if os.environ.get("FAKE_NAVLAB") == "old" and flag:
        print(f'unknown argument "{flag}" for `navlab eval`\n  hint: navlab eval --help',
              file=sys.stderr)
        return 2
    out = argv[argv.index("--output") + 1]
    episodes = int(argv[argv.index("--episodes") + 1])
    os.makedirs(out, exist_ok=True)
    steps, window, layers, heads, hidden = 12, 4, 2, 2, 6
    with open(os.path.join(out, "eval.toml"), "w") as f:
        f.write('[eval]\nepisodes = %d\n' % episodes)
    with open(os.path.join(out, "episodes.csv"), "w") as f:
        f.write("episode,phase,steps,return,success,platform_x,platform_y,platform_radius,"
                "platform_present,latency,stuck\n")
        for e in range(episodes):
            f.write(f"{e},acquisition,{steps},0.5,1,1.0,0.5,0.75,1,{steps},no\n")
    with open(os.path.join(out, "trace.csv"), "w") as f:
        f.write("episode,step,x,y,heading,action,reward\n")
        for e in range(episodes):
            for s in range(steps + 1):
                a = 2 * math.pi * (s / steps) + e
                f.write(f"{e},{s},{3 * math.cos(a):.6f},{3 * math.sin(a):.6f},0,3,0\n")
    if flag == "--attention":
        with open(os.path.join(out, "attention.csv"), "w") as f:
            f.write("episode,step,layer,head,key_step,lag,weight\n")
            for e in range(episodes):
                for s in range(steps):
                    keys = list(range(max(0, s - window + 1), s + 1))
                    for layer in range(layers):
                        for h in range(heads):
                            raw = [math.exp(-(s - k) * (h + 1) / (layer + 1)) for k in keys]
                            z = sum(raw)
                            for k, r in zip(keys, raw):
                                f.write(f"{e},{s},{layer},{h},{k},{s - k},{r / z:.6f}\n")
    elif flag == "--hidden":
        with open(os.path.join(out, "hidden.csv"), "w") as f:
            f.write("episode,step," + ",".join(f"h{i}" for i in range(hidden)) + "\n")
            for e in range(episodes):
                for s in range(steps + 1):
                    f.write(f"{e},{s}," + ",".join(f"{math.sin(0.3 * s * (i + 1) + e):.6f}"
                                                   for i in range(hidden)) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
