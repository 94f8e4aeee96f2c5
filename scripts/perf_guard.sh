#!/usr/bin/env bash
# Performance regression guard (issue 6, item 4): run before committing a change that could
# slow ScanForge down. NOT part of CI's pass/fail: timings never are (machines are shared and
# noisy). It warns; with --strict it also exits 1 when a stage is flagged.
#
# What it does: simulates a fixed capture once (the shipped data/spot.obj at 20 cm, 90 frames,
# seed 3; cached in the build folder), runs `scanforge reconstruct` on it N times with a fixed
# box, voxel and truncation, takes the median of each stage of the report's stage_seconds
# (bounds, integrate, integrate_kernels, extract, write) and of the process's wall time and
# peak memory, and compares them with the reference figures in bench/cpu/perf_reference.json
# (written by --record, or by bench/cpu/run.sh). A stage is flagged SLOWER only when both
#   median > FACTOR x reference median        (default FACTOR 1.5)
#   fastest run now > slowest reference run    (beyond the run-to-run spread of both)
# hold. A reference recorded on another CPU model is compared anyway, with a warning.
#
# Usage: scripts/perf_guard.sh [--build DIR] [--runs N] [--factor F] [--record] [--strict]
#                              [--reference FILE] [--threads N]
#   --build DIR    ScanForge build folder (default: $SCANFORGE_BUILD, else build-cpubench, else build)
#   --runs N       reconstruct runs (default 5; the median of N is compared)
#   --record       write the reference file from this run instead of comparing
#   --threads N    pass --threads N to the CLI (default 0 = all cores)
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${SCANFORGE_BUILD:-}"
RUNS=5
FACTOR=1.5
RECORD=0
STRICT=0
THREADS=0
REFERENCE="$REPO/bench/cpu/perf_reference.json"
while [[ $# -gt 0 ]]; do
  case "$1" in
    --build) BUILD="$2"; shift 2 ;;
    --runs) RUNS="$2"; shift 2 ;;
    --factor) FACTOR="$2"; shift 2 ;;
    --record) RECORD=1; shift ;;
    --strict) STRICT=1; shift ;;
    --threads) THREADS="$2"; shift 2 ;;
    --reference) REFERENCE="$2"; shift 2 ;;
    -h|--help) sed -n '2,25p' "$0"; exit 0 ;;
    *) echo "perf_guard: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
if [[ -z "$BUILD" ]]; then
  for b in "$REPO/build-cpubench" "$REPO/build"; do
    if [[ -x "$b/scanforge" ]]; then BUILD="$b"; break; fi
  done
fi
CLI="${BUILD:-$REPO/build}/scanforge"
if [[ ! -x "$CLI" ]]; then
  echo "perf_guard: no CLI at $CLI: build first (cmake --build BUILD) or pass --build DIR" >&2
  exit 2
fi
if [[ "$RUNS" -lt 3 ]]; then echo "perf_guard: --runs must be at least 3" >&2; exit 2; fi

# The fixed capture. Changing any of these makes old reference figures meaningless: the
# reference file records them and the comparison refuses a mismatch.
MESH="$REPO/data/spot.obj"
SIM_ARGS="--size 0.2 --frames 90 --seed 3"
RECON_ARGS="--voxel 0.002 --trunc 0.008 --min-depth 0.1 --max-depth 5.0 --device cpu --threads $THREADS"
WORK="$(dirname "$CLI")/perf-guard"
CAP="$WORK/spot-0.2m-90f-s3"
mkdir -p "$WORK"
if [[ ! -f "$CAP/scanforge_sim.json" ]]; then
  rm -rf "$CAP"
  echo "perf_guard: simulating the fixed capture into $CAP (once)"
  "$CLI" simulate "$MESH" -o "$CAP" $SIM_ARGS -q
fi
BOX="$(/usr/bin/python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["suggested_box"])' "$CAP/scanforge_sim.json")"

TMP="$(mktemp -d "${TMPDIR:-/tmp}/sf-perf-guard.XXXXXX")"
trap 'rm -rf "$TMP"' EXIT
LOAD_BEFORE="$(cut -d' ' -f1 /proc/loadavg)"
TIME_BIN=""
[[ -x /usr/bin/time ]] && TIME_BIN=/usr/bin/time
echo "perf_guard: $RUNS runs of: scanforge reconstruct $CAP --box $BOX $RECON_ARGS"
for i in $(seq 1 "$RUNS"); do
  start=$(date +%s.%N)
  if [[ -n "$TIME_BIN" ]]; then
    $TIME_BIN -f '%M' -o "$TMP/rss$i.txt" "$CLI" reconstruct "$CAP" -o "$TMP/out.stl" --box "$BOX" $RECON_ARGS \
      --report "$TMP/r$i.json" -q
  else
    "$CLI" reconstruct "$CAP" -o "$TMP/out.stl" --box "$BOX" $RECON_ARGS --report "$TMP/r$i.json" -q
    echo 0 > "$TMP/rss$i.txt"
  fi
  end=$(date +%s.%N)
  echo "$start $end" > "$TMP/wall$i.txt"
  printf '.'
done
echo
LOAD_AFTER="$(cut -d' ' -f1 /proc/loadavg)"

/usr/bin/python3 - "$TMP" "$RUNS" "$REFERENCE" "$RECORD" "$FACTOR" "$STRICT" "$CLI" "$CAP" "$BOX" \
  "$SIM_ARGS" "$RECON_ARGS" "$LOAD_BEFORE" "$LOAD_AFTER" "$REPO" <<'PY'
import datetime, json, os, platform, statistics, subprocess, sys
tmp, runs, ref_path, record, factor, strict, cli, cap, box, sim_args, recon_args, l0, l1, repo = sys.argv[1:]
runs, record, factor, strict = int(runs), record == "1", float(factor), strict == "1"

def lscpu_model():
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"

samples = {}
for i in range(1, runs + 1):
    r = json.load(open(os.path.join(tmp, f"r{i}.json")))
    for k, v in r["stage_seconds"].items():
        samples.setdefault(k, []).append(float(v))
    s, e = open(os.path.join(tmp, f"wall{i}.txt")).read().split()
    samples.setdefault("process_wall", []).append(float(e) - float(s))
    rss = float(open(os.path.join(tmp, f"rss{i}.txt")).read().strip().splitlines()[-1] or 0)
    if rss > 0:
        samples.setdefault("peak_rss_mb", []).append(rss / 1024.0)
    triangles = r["mesh"]["triangles"]
    volume_dims = r["volume"]["dims"]

stats = {k: {"median": statistics.median(v), "min": min(v), "max": max(v), "samples": v} for k, v in samples.items()}
order = [k for k in ("bounds", "integrate", "integrate_kernels", "save_volume", "extract", "write",
                     "process_wall", "peak_rss_mb") if k in stats]
setup = {"mesh": "data/spot.obj", "simulate": sim_args, "reconstruct": recon_args, "box": box,
         "volume_dims": volume_dims, "triangles": triangles}
machine = {"cpu": lscpu_model(), "cores": os.cpu_count(),
           "mem_gb": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)}
try:
    commit = subprocess.run(["git", "-C", repo, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
except OSError:
    commit = ""

busy = float(l0) > 0.5 * (os.cpu_count() or 1) or float(l1) > 0.5 * (os.cpu_count() or 1)
unit = lambda k: "MB" if k == "peak_rss_mb" else "s"
if record:
    out = {"what": "scripts/perf_guard.sh reference figures (issue 6 item 4); per-stage seconds of "
                   "`scanforge reconstruct` on a fixed simulated capture, median of N runs",
           "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
           "commit": commit, "machine": machine, "load_avg_1min": [float(l0), float(l1)],
           "runs": runs, "setup": setup, "stages": stats}
    with open(ref_path + ".tmp", "w") as fh:
        json.dump(out, fh, indent=2)
    os.replace(ref_path + ".tmp", ref_path)
    print(f"perf_guard: recorded {ref_path} ({machine['cpu']}, {runs} runs, commit {commit})")
    for k in order:
        s = stats[k]
        print(f"  {k:18s} median {s['median']:9.4f} {unit(k)}  (min {s['min']:.4f}, max {s['max']:.4f})")
    if busy:
        print(f"perf_guard: WARNING: the machine was busy (load {l0} -> {l1} on {os.cpu_count()} cores): "
              "consider recording again on a quieter machine")
    sys.exit(0)

if not os.path.exists(ref_path):
    print(f"perf_guard: no reference at {ref_path}: run scripts/perf_guard.sh --record (or bench/cpu/run.sh) first")
    for k in order:
        print(f"  {k:18s} median {stats[k]['median']:9.4f} {unit(k)}")
    sys.exit(0)
ref = json.load(open(ref_path))
for key in ("mesh", "simulate", "reconstruct", "box"):
    if ref["setup"].get(key) != setup[key] and not (key == "reconstruct" and
            ref["setup"][key].split("--threads")[0] == setup[key].split("--threads")[0]):
        print(f"perf_guard: the reference was recorded with another {key} ({ref['setup'].get(key)!r} vs "
              f"{setup[key]!r}): record it again (--record)")
        sys.exit(0)
if ref["machine"].get("cpu") != machine["cpu"] or ref["machine"].get("cores") != machine["cores"]:
    print(f"perf_guard: WARNING: reference from another machine ({ref['machine'].get('cpu')}, "
          f"{ref['machine'].get('cores')} cores) than this one ({machine['cpu']}, {machine['cores']} cores): "
          "ratios are indicative only")
if busy:
    print(f"perf_guard: WARNING: the machine is busy (load {l0} -> {l1} on {os.cpu_count()} cores): "
          "timings may be inflated; run again when it is quieter before trusting a flag")
print(f"perf_guard: reference {ref['date']} commit {ref.get('commit', '?')}, {ref['runs']} runs; now {runs} runs; "
      f"flag = median > {factor:g}x reference AND fastest now > slowest reference")
print(f"  {'stage':18s} {'now median':>11s} {'now min..max':>19s} {'ref median':>11s} {'ref min..max':>19s} {'ratio':>6s}  verdict")
flagged = []
for k in order:
    if k not in ref["stages"]:
        print(f"  {k:18s} {stats[k]['median']:11.4f}   (no reference figure)")
        continue
    s, r = stats[k], ref["stages"][k]
    ratio = s["median"] / r["median"] if r["median"] > 0 else float("inf")
    tiny = r["median"] < 0.005 and k != "peak_rss_mb"  # a few ms: timer and scheduler noise dominate
    slower = ratio > factor and s["min"] > r["max"] and not tiny
    faster = ratio < 1 / factor and s["max"] < r["min"] and not tiny
    verdict = "SLOWER" if slower else ("faster" if faster else ("ok (too short to judge)" if tiny else "ok"))
    if slower:
        flagged.append(k)
    print(f"  {k:18s} {s['median']:11.4f} {s['min']:9.4f}..{s['max']:<9.4f} {r['median']:11.4f} "
          f"{r['min']:9.4f}..{r['max']:<9.4f} {ratio:6.2f}  {verdict}")
if flagged:
    print(f"perf_guard: FLAGGED {', '.join(flagged)}: slower than {factor:g}x the reference and beyond the "
          "run-to-run spread. Re-run once (machines are noisy); if it persists, profile before committing.")
    sys.exit(1 if strict else 0)
print("perf_guard: no stage slower than the reference beyond noise")
PY
