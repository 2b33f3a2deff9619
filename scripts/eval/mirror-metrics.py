#!/usr/bin/env python3
"""Attention mirroring against the geometric mirror, over seeds: for one-handed
prompts, `salad edit --kind mirror` and `--kind reflect` from the same source; prints
each wrist's highest point (m) in the source and both edits, whether the attention edit
raised the other hand (its wrist above the first's and at least 0.3 m above where it was
in the source), and the attention edit's distance (mm, pelvis-aligned) from the exact
mirror. Usage: scripts/eval/mirror-metrics.py [MODEL] [SALAD] [SEEDS]"""
import json, os, subprocess, sys, tempfile

model = sys.argv[1] if len(sys.argv) > 1 else "web/model"
salad = sys.argv[2] if len(sys.argv) > 2 else "target/release/salad"
seeds = int(sys.argv[3]) if len(sys.argv) > 3 else 6
tmp = tempfile.mkdtemp()
L, R = 20, 21  # wrists


def run(kind, prompt, seed, out, extra=()):
    subprocess.run([salad, "edit", "--kind", kind, "--model", model, "--prompt", prompt, "--seconds", "4",
                    "--seed", str(seed), "--out", out, "--source-out", out + ".src.json", *extra],
                   check=True, stdout=subprocess.DEVNULL)
    return json.load(open(out))["joints"], json.load(open(out + ".src.json"))["joints"]


def top(j, w):
    return max(f[w][1] for f in j)


def mpjpe(a, b):
    tot = n = 0
    for fa, fb in zip(a, b):
        for ja, jb in zip(fa, fb):
            tot += sum(((ja[k] - fa[0][k]) - (jb[k] - fb[0][k])) ** 2 for k in range(3)) ** 0.5
            n += 1
    return 1000 * tot / n


for prompt, first, other in [("a person waves with the right hand", R, L), ("a person raises the left hand", L, R)]:
    raised = 0
    for seed in range(seeds):
        m, src = run("mirror", prompt, seed, os.path.join(tmp, "m.json"), ("--mirror", "all"))
        g, _ = run("reflect", prompt, seed, os.path.join(tmp, "g.json"))
        ok = top(m, other) > top(m, first) and top(m, other) > top(src, other) + 0.3
        raised += ok
        print(f"{prompt!r} seed {seed}: source {top(src, first):.2f}/{top(src, other):.2f} m, "
              f"mirror {top(m, first):.2f}/{top(m, other):.2f}, exact {top(g, first):.2f}/{top(g, other):.2f} "
              f"(first/other wrist); other hand raised: {ok}; {mpjpe(m, g):.0f} mm from the exact mirror")
    print(f"{prompt!r}: the other hand raised on {raised} of {seeds} seeds")
