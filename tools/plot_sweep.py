#!/usr/bin/python3
"""Draws a policy sweep's JSON (deformray sweep --json FILE) to PNG.

  tools/plot_sweep.py sweep.json [-o sweep.png]

Top: per-frame time of each policy (one panel each), stacked as build, refit and render, with
the sweep's `ideal` bound (a freshly built tree's render at refit's cost) as a line on every
panel when the sweep has one. Bottom: the SAH-cost ratio and the volume ratio to the last build, over frames, with each
policy's rebuilds marked. Needs matplotlib (Debian: python3-matplotlib).
"""
import argparse
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def load(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError) as e:
        sys.exit(f"plot_sweep: {path}: {e}")


PARTS = (("build_ms", "build", "#d62728"), ("refit_ms", "refit", "#ff7f0e"), ("render_ms", "render", "#1f77b4"))


def frame_totals(entry):
    return [sum(r[k] for k, _, _ in PARTS) for r in entry["frames"]]


def stacked_times(axes, policies, ideal):
    parts = PARTS
    top = max(t for p in policies + ([ideal] if ideal else []) for t in frame_totals(p))
    for ax, p in zip(axes, policies):
        frames = [r["frame"] for r in p["frames"]]
        ax.stackplot(frames, *[[r[k] for r in p["frames"]] for k, _, _ in parts],
                     labels=[label for _, label, _ in parts], colors=[c for _, _, c in parts], step="mid")
        if ideal:
            ax.step([r["frame"] for r in ideal["frames"]], frame_totals(ideal), where="mid",
                    color="black", linestyle="--", linewidth=1, label="ideal")
        # The table's own total (with --repeat, the median run's), so that the plot and the
        # sweep's table agree; the stacked frames are per-frame medians.
        total = p.get("total_s", sum(r[k] for r in p["frames"] for k, _, _ in parts) / 1000)
        ax.set_ylim(0, top * 1.05)
        ax.set_ylabel("ms")
        ratio = p.get("ratio_to_ideal")
        ax.set_title(f"{p['policy']}: {total:.2f} s in all, {p['rebuilds']} rebuilds"
                     + (f", {ratio:.2f}x ideal" if ratio is not None else "")
                     + ("  (best)" if p.get("best") else ""), fontsize=9, loc="left")
    axes[0].legend(loc="upper left", fontsize=8, ncol=4)


def ratios(ax, policies):
    for p in policies:
        frames = [r["frame"] for r in p["frames"]]
        line, = ax.plot(frames, [r["sah_ratio"] for r in p["frames"]], label=f"{p['policy']} SAH")
        ax.plot(frames, [r["volume_ratio"] for r in p["frames"]], linestyle="--", color=line.get_color(),
                label=f"{p['policy']} volume")
        rebuilt = [r["frame"] for r in p["frames"] if r["action"] == "build"]
        ax.plot(rebuilt, [1.0] * len(rebuilt), marker="v", linestyle="none", color=line.get_color())
    ax.set_xlabel("frame")
    ax.set_ylabel("ratio to the last build")
    ax.set_yscale("log")
    ax.set_title("SAH cost (solid) and summed volume (dashed) against the last build; ▼ = rebuild")
    ax.legend(fontsize=7, ncol=2)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("json")
    parser.add_argument("-o", "--output", default=None, help="PNG to write (default: beside the JSON)")
    args = parser.parse_args()
    data = load(args.json)
    entries = data.get("policies") or sys.exit(f"plot_sweep: {args.json}: no policies")
    # The ideal renders nothing: it is drawn over the policies' panels, not as one of them.
    ideal = next((p for p in entries if p["policy"] == "ideal"), None)
    policies = [p for p in entries if p["policy"] != "ideal"]
    if not policies:
        sys.exit(f"plot_sweep: {args.json}: no policies")
    n = len(policies)
    fig, axes = plt.subplots(n + 1, 1, figsize=(11, 1.6 * n + 4),
                             gridspec_kw={"height_ratios": [1] * n + [2.5]}, sharex=True)
    stacked_times(axes[:n], policies, ideal)
    ratios(axes[n], policies)
    title = f"policy sweep of {data.get('sequence', '?')}"
    if ideal:
        title += f"; ideal {ideal['total_s']:.2f} s"
    fig.suptitle(title)
    fig.tight_layout()
    out = args.output or args.json.rsplit(".", 1)[0] + ".png"
    fig.savefig(out, dpi=110)
    print(f"plot_sweep: wrote {out}")


if __name__ == "__main__":
    main()
