#!/usr/bin/env bash
# Regenerates every figure and picture the documents show, and writes the generated text into
# the marked regions of README.md and docs/performance.md (between `<!-- figures:NAME -->` and
# `<!-- /figures:NAME -->`), so that no document quotes a figure that its files do not hold.
#
#   tools/figures.sh            measure everything (takes a while), then fill the documents
#   tools/figures.sh --splice   fill the documents again from the saved outputs in docs/figures/
#   tools/figures.sh --quick    a short, small run of every step into out/figures-quick/, with
#                               filled copies of the documents there; the repository is untouched
#                               (--quick --splice: fill those copies again from that run's outputs)
#
# What it runs (the full run; --quick makes each one smaller):
#   tools/bench embree --workload all --runs 5 --threads 2          -> docs/figures/embree.txt
#     (and again once the sweeps are done, minutes later,             -> docs/figures/embree-2.txt)
#   tools/bench --sizes 10k,100k,1M,10M --runs 3 --threads 2        -> docs/figures/scaling.txt
#   tools/sweep-all.sh --resolution 320x240 --repeat 3 --clock cpu  -> docs/figures/sweeps.txt
#     (its explode sweep is docs/sweep-explode.{json,txt}, drawn by tools/plot_sweep.py)
#   deformray plan sequences/NAME.toml --chunks 4 --threads 2       -> docs/figures/plan.txt
#   deformray render sequences/default.toml --frames 24             -> docs/default.png
# Run it on a quiet machine: the figures are timings. DR_BUILD_DIR picks the build (default build).
set -euo pipefail
cd "$(dirname "$0")/.."

quick=false measure=true
for arg in "$@"; do
  case "$arg" in
    --quick) quick=true ;;
    --splice) measure=false ;;
    -h | --help) sed -n '2,/^set -euo/{/^#/s/^# \{0,1\}//p}' "$0"; exit 0 ;;
    *) echo "figures: unknown argument '$arg' (see tools/figures.sh --help)" >&2; exit 2 ;;
  esac
done

build=${DR_BUILD_DIR:-build}
bin=$build/deformray
if $quick; then
  dest=out/figures-quick        # pictures and sweep files
  raw=$dest/figures             # the programs' own output
  docs_out=$dest                # filled copies of the documents
else
  dest=docs
  raw=docs/figures
  docs_out=.
fi
scratch=out/figures-scratch   # rendered frames and every sweep; not kept
$quick && scratch=$dest/scratch
mkdir -p "$raw" "$dest"

if $measure; then
  if $quick; then
    embree_args=(--workload all --runs 1 --threads 2 --subdiv 0 --frames 3 --res 64)
    scaling_args=(--sizes 10k,100k --runs 1 --threads 2)
    sweep_args=(--resolution 64x48 --repeat 1 --clock cpu)
    sweep_frames=3
    small=(--resolution 160x120)  # the picture and the plans
  else
    embree_args=(--workload all --runs 5 --threads 2)
    scaling_args=(--sizes 10k,100k,1M,10M --runs 3 --threads 2)
    sweep_args=(--resolution 320x240 --repeat 3 --clock cpu)
    sweep_frames=48
    small=()
  fi
  cmake --build "$build" -j"$(nproc)" --target deformray deformray-bench >/dev/null
  rm -rf "$scratch" && mkdir -p "$scratch"
  start=$SECONDS
  # The machine, and how busy it was when the run began: the figures are timings.
  { lscpu | sed -n 's/^Model name: *//p' | head -1; nproc; cut -d' ' -f1 /proc/loadavg; } \
    > "$raw/machine.txt"

  echo "figures: the picture" >&2
  "$bin" render sequences/default.toml --frames 24 -o "$scratch/default.####.png" --overwrite \
    -q "${small[@]}"
  mv "$scratch/default.0024.png" "$dest/default.png"

  # tools/bench builds first; keep only the program's own lines. Run twice, minutes apart: the
  # spread of the two is what a reader should take a ratio to be.
  run_embree() {
    echo "figures: Embree comparison" >&2
    DR_BUILD_DIR=$build tools/bench embree "${embree_args[@]}" | sed -n '/^deformray-bench/,$p' \
      > "$raw/$1"
  }
  run_embree embree.txt

  echo "figures: scaling" >&2
  DR_BUILD_DIR=$build tools/bench "${scaling_args[@]}" | sed -n '/^deformray-bench/,$p' \
    > "$raw/scaling.txt"

  echo "figures: policy sweeps of every sequence" >&2
  SWEEP_OUT=$scratch/sweeps SWEEP_FRAMES=$sweep_frames tools/sweep-all.sh "${sweep_args[@]}" \
    > "$raw/sweeps.txt"
  cp "$scratch/sweeps/explode.json" "$dest/sweep-explode.json"
  cp "$scratch/sweeps/explode.txt" "$dest/sweep-explode.txt"
  tools/plot_sweep.py "$dest/sweep-explode.json" -o "$dest/sweep-explode.png" >/dev/null

  run_embree embree-2.txt

  echo "figures: time and memory per frame" >&2
  : > "$raw/plan.txt"
  for seq in sequences/*.toml; do
    "$bin" plan "$seq" --chunks 4 --threads 2 "${small[@]}" >> "$raw/plan.txt"
  done
  if ! $quick; then
    "$bin" plan sequences/large.toml --chunks 4 --threads 2 --resolution 3840x2160 >> "$raw/plan.txt"
  fi
  echo "figures: measured in $((SECONDS - start)) s" >&2
fi

# Fill the marked regions from the saved outputs.
python3 - "$raw" "$dest" "$docs_out" README.md docs/performance.md <<'EOF'
import os
import re
import sys

raw, dest, docs_out, *docs = sys.argv[1:]


def read(name):
    with open(os.path.join(raw, name)) as f:
        return f.read()


def table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def embree_run(name):
    """One run of the Embree comparison: its first line, its parts by workload, its rows."""
    text = read(name)
    head = text.splitlines()[0]
    parts = re.split(r"^workload (\S+): ", text, flags=re.M)
    row = re.compile(r"^  (.*?)\s+([\d.]+|-)\s+([\d.]+|-)\s+([\d.]+x|-)\s*(.*)$")
    work = {}
    for name, body in zip(parts[1::2], parts[2::2]):
        rows = {}
        for line in body.splitlines():
            m = row.match(line)
            if m:
                rows[m.group(1)] = m.groups()[1:]
        work[name] = rows
    return head, parts, work


def embree():
    """The Embree comparison, both runs: one column per workload, deformray / Embree."""
    head, parts, work = embree_run("embree.txt")
    _, _, work2 = embree_run("embree-2.txt")
    names = list(work)
    wanted = [
        ("build ms (SAH | MEDIUM)", "SAH build, with the trace tree"),
        ("refit ms (refit | DYNAMIC LOW scene, REFIT)", "refit, with the trace tree"),
        ("primary Mrays/s, rebuilt tree", "primary rays, rebuilt tree"),
        ("primary Mrays/s, refit tree", "primary rays, refit tree"),
        ("shadow Mrays/s, rebuilt tree", "shadow rays, rebuilt tree"),
        ("shadow Mrays/s, refit tree", "shadow rays, refit tree"),
        ("frame ms, best policy", "best policy's frame"),
    ]

    def find(rows, prefix):
        for label, values in rows.items():
            if label.startswith(prefix):
                return label, values
        sys.exit(f"figures: the Embree comparison has no row '{prefix}'")

    ratios, absolute = [], []
    for prefix, title in wanted:
        cells, abs_cells, target = [], [], ""
        for n in names:
            label, (dr, em, ratio, verdict) = find(work[n], prefix)
            runs = []
            for lab, (_, _, r, v) in (find(work[n], prefix), find(work2[n], prefix)):
                run = f"{float(r.rstrip('x')):.2f}"
                if prefix.startswith("frame ms, best policy"):
                    run += " (" + re.search(r"\((\S+) \|", lab).group(1) + ")"
                runs.append(run + (" **not met**" if v.endswith("NOT met") else ""))
            cells.append(" / ".join(runs))
            abs_cells.append(f"{dr} / {em}")
            target = " ".join(verdict.split()[:2]).replace("<=", "≤").replace(">=", "≥")
        ratios.append([title] + cells + [target])
        unit = "ms" if " ms" in prefix else "Mrays/s"
        absolute.append([f"{title} ({unit})"] + abs_cells)
    cols = [n.upper() if n == "w1" else n for n in names]
    m = re.search(r"(\d+) threads .*Embree (\S+) .*deformray (\S+) traversal", head)
    threads, version, isa = m.groups() if m else ("?", "?", "?")
    work = re.compile(r"shadow rays at frame (\d+): rebuilt tree ([\d.]+) boxes \+ ([\d.]+) tris per "
                      r"ray; refit tree ([\d.]+) boxes \+ ([\d.]+) tris")
    f, rb, rt, fb, ft = work.search(parts[names.index("explode") * 2 + 2]).groups()
    explode_work = (f"{float(fb):.0f} boxes + {float(ft):.0f} triangles per shadow ray at frame {f} "
                    f"against {float(rb):.0f} + {float(rt):.0f} on the rebuilt tree")
    hits = re.search(r"primary hits at frame \d+: ([\d.]+)% of pixels", parts[names.index("w1") * 2 + 2])
    return {
        "w1-primary-hits": f"{float(hits.group(1)):.0f}%",
        "explode-shadow-work": explode_work,
        "embree": table(["deformray / Embree"] + cols + ["target"], ratios),
        "embree-absolute": table(["deformray / Embree"] + cols, absolute),
        "embree-setup": f"{threads} threads, Embree {version}, deformray's {isa} kernels",
    }


def scaling():
    text = read("scaling.txt")
    rows, current, out = {}, None, []
    for line in text.splitlines()[2:]:
        f = line.split()
        if len(f) == 10:
            current = f[0]
            rows.setdefault(current, {})[f[1]] = f
        elif "peak RSS" in line and current:
            per = re.search(r"([\d.]+) bytes per triangle", line).group(1)
            sah, refit = rows[current]["sah"], rows[current]["sah+refit"]
            n = float(f"{int(current):.1g}")  # the size asked for: 999,600 triangles is 1M
            size = f"{n / 1e6:g}M" if n >= 1e6 else f"{n / 1e3:g}k"
            mrays = float(sah[6])
            out.append([size, sah[3], refit[4], f"{mrays:.2f} ({1e3 / mrays:.0f})",
                        f"{float(sah[7]):.1f} + {float(sah[8]):.1f}", f"{float(per):.0f} B"])
    return {"scaling": table(["triangles", "build ms", "refit ms", "Mrays/s (ns per ray)",
                              "boxes + triangles per ray", "peak memory per triangle"], out)}


def sweeps():
    rows = []
    for line in read("sweeps.txt").splitlines()[1:]:
        name, best, best_s, auto_s, ideal_s, ratio, to_ideal = line.split()
        rows.append([name, best, best_s, auto_s, ratio, ideal_s, to_ideal])
    worst = max(rows, key=lambda r: float(r[4]))
    within = (float(worst[4]) - 1) * 100
    headline = (f"auto's total is within {within:.0f}% of the best fixed policy's on every "
                f"shipped sequence (the furthest: {worst[0]}, {worst[4]}x)" if within > 0 else
                "auto's total is at or below the best fixed policy's on every shipped sequence")
    # The explode sweep's own table, whose totals the summary above and the plot also show.
    with open(os.path.join(dest, "sweep-explode.txt")) as f:
        explode_txt = f.read().rstrip("\n")
    policies = {}
    for line in explode_txt.splitlines()[1:]:
        f = line.split()
        if len(f) >= 8 and not line.startswith("("):
            policies[f[0]] = (int(f[1]), float(f[5]))
    best = min((p for p in policies if p not in ("auto", "ideal")), key=lambda p: policies[p][1])
    (auto_rebuilds, auto_s), best_s = policies["auto"], policies[best][1]
    explode_line = (f"auto {auto_s:.3f} s with {auto_rebuilds} rebuilds, the best fixed policy "
                    f"({best}) {best_s:.3f} s: {auto_s / best_s:.3f}x")
    return {
        "sweeps": table(["sequence", "best fixed policy", "its total s", "auto s", "auto / best",
                         "ideal s", "auto / ideal"], rows),
        "sweeps-headline": headline,
        "sweep-explode": "```\n" + explode_txt + "\n```",
        "sweep-explode-line": explode_line,
    }


def plan():
    rows = []
    for block in re.split(r"^(?=plan: )", read("plan.txt"), flags=re.M):
        if not block.strip():
            continue
        m1 = re.match(r"plan: sequences/(\S+)\.toml, frames \S+ \(\d+\), (\d+x\d+), (\d+) spp", block)
        m2 = re.search(r"load ([\d.]+) s .*; frame \d+ \(builds the trees\) ([\d.]+) s; next frame "
                       r"([\d.]+) s; peak (\d+) MiB", block)
        rows.append([f"`{m1.group(1)}`", f"{m1.group(2)}, {m1.group(3)}",
                     f"{float(m2.group(1)):.2f}", f"{float(m2.group(2)):.2f}",
                     f"{float(m2.group(3)):.2f}", m2.group(4)])
    return {"plan": table(["sequence", "size, spp", "load s", "first frame s", "next frame s",
                           "peak MiB"], rows)}


def machine():
    model, cores, load = (read("machine.txt").split("\n") + ["", ""])[:3]
    busy = f", load average {load} when the run began" if load else ""
    return {"machine": f"{model}, {cores} cores{busy}"}


regions = {}
for part in (embree, scaling, sweeps, plan, machine):
    regions.update(part())

marker = re.compile(r"(<!-- figures:([\w-]+) -->)(.*?)(<!-- /figures:\2 -->)", re.S)
for doc in docs:
    with open(doc) as f:
        text = f.read()

    def fill(m):
        name = m.group(2)
        if name not in regions:
            sys.exit(f"figures: {doc}: no figure named '{name}'")
        body = regions[name]
        sep = "\n" if "\n" in body else ""
        return m.group(1) + sep + body + sep + m.group(4)

    filled = marker.sub(fill, text)
    out = os.path.join(docs_out, doc)
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    with open(out, "w") as f:
        f.write(filled)
    print(f"figures: {out}: {len(marker.findall(text))} regions filled")
EOF
