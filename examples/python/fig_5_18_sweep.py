"""The Fig. 5.18 sweep for one group count, from Python: radial Scenario 2 with M groups of
n = 1..10 robots each, seeds as `swarmseg batch fig-5-18` chooses them (base + 100 M + n), and
the segregation error averaged over the ten runs, tick by tick.

    python examples/python/fig_5_18_sweep.py --groups 5            # 50,000 ticks per run
    python examples/python/fig_5_18_sweep.py --groups 3 --steps 5000 --out fig-5-18-m3.png

Plots the mean error with matplotlib when it is installed (else prints a few values).
"""

import argparse

import numpy as np

import swarmseg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--groups", type=int, default=5, help="M, the number of groups (2-10)")
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--seed", type=int, default=1, help="base seed (as `batch fig-5-18 --seed`)")
    ap.add_argument("--every", type=int, default=100, help="record every K-th tick")
    ap.add_argument("--out", default=None, help="write the plot here (default: show it)")
    a = ap.parse_args()

    base = swarmseg.Scenario()  # radial Scenario 2, the parameters of Sec. 5.2.2.1
    errors, ticks = [], None
    for n in range(1, 11):
        sc = base.copy()
        sc.name = f"fig-5-18-m{a.groups}-n{n}"
        sc.groups = [n] * a.groups
        sc.seed = a.seed + 100 * a.groups + n
        run = swarmseg.sim(sc, steps=a.steps, record_every=a.every)
        s = run.summary
        print(f"M={a.groups} n={n:2}: final error {s['final_error']:.4f}, "
              f"first segregated tick {s['first_segregated_tick']}")
        errors.append(run.metrics["segregation_error"])
        ticks = run.metrics["tick"]
    mean = np.mean(errors, axis=0)
    time = ticks * base.dt

    try:
        import matplotlib

        if a.out:
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: the mean error at a few times")
        for k in np.linspace(0, len(time) - 1, 6).astype(int):
            print(f"  t = {time[k]:8.1f} s  mean error {mean[k]:.4f}")
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(time, mean)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean segregation error")
    ax.set_title(f"radial Scenario 2, {a.groups} groups × 1–10 robots (mean of 10 runs)")
    ax.set_ylim(bottom=0)
    fig.tight_layout()
    if a.out:
        fig.savefig(a.out, dpi=120)
        print(f"wrote {a.out}")
    else:
        plt.show()


if __name__ == "__main__":
    main()
