#!/usr/bin/env bash
# The GPU backend's check on a machine with a GPU (issue 17), one JSON summary at the end:
#   1. the GPU tests, with a missing adapter a failure (NEVSTEREO_REQUIRE_GPU=1): every kernel against its CPU
#      twin (gpu_kernels, gpu_losses), the backend choice (gpu_select), a training step against the CPU step
#      (train_step), the limits check (train_faults), whole views rendered against the CPU renderer (render_gpu),
#      the test preset trained on both backends (train_gpu);
#   2. `bench field` for the peer, cpu and paper presets on both backends (the adapter named in its JSON);
#   3. the cpu demo with `--backend gpu` (the field stages train and render on the GPU, Mv-CG's photometric
#      Jacobians included; stereo, Mv-CG's solver and fusion stay on the CPU), then its refined field rendering
#      the held-out views with `render --backend gpu`.
# Sized to finish in under 8 minutes on a real GPU (short step counts: 5 timed steps per workload, the demo's
# own schedule). `--quick` shrinks everything (1 timed step, batches of 256 rays, 512 peer rays, the
# test-preset demo at 20 iterations of 256 rays with one virtual view per camera and no photometric term in
# Mv-CG, without train_gpu, which takes about 95 s there) to check
# the script end to end on a software device (lavapipe), where the figures are a correctness run, not speed
# figures. Not yet run on a real GPU: the 8 minutes are a design target (the demo's stereo and Mv-CG stay on
# the CPU cores).
#
# usage: scripts/gpu-check.sh [--quick] [--out DIR] [--no-build]
#   --out DIR    where the logs, the demo and summary.json go (default: gpu-check-out)
#   --no-build   use target/release as it is (the tests are then run from their built binaries by cargo)
# needs: cargo (the workspace's toolchain), python3 (the summary); NEVSTEREO_SHARED / NEVSTEREO_DATA as for
# any bench run. Exit status: 0 when every step passed, 1 otherwise (the summary says which).
set -u
cd "$(dirname "$0")/.."
quick=0
out=gpu-check-out
build=1
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=1 ;;
    --out) out="$2"; shift ;;
    --no-build) build=0 ;;
    -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
    *) echo "gpu-check: unknown argument $1" >&2; exit 2 ;;
  esac
  shift
done
mkdir -p "$out"
out=$(cd "$out" && pwd)
bin=target/release/nevstereo
export NEVSTEREO_REQUIRE_GPU=1
if [ "$quick" = 1 ]; then
  steps=1; max_batch=256; peer_rays=512; demo_preset=test
  # the software device renders about 50x slower than the CPU: one virtual view per camera and Mv-CG without
  # its photometric term keep the demo's rendering to a few minutes there (render_gpu covers the Jacobians)
  demo_sets=(--set field.iters=20 --set field.batch_rays=256 --set pairs.views=1 --set mvcg.lambda_nerf=0)
  tests=(--test gpu_kernels --test gpu_losses --test gpu_select --test train_step --test train_faults --test render_gpu)
else
  steps=5; max_batch=4096; peer_rays=4096; demo_preset=cpu; demo_sets=()
  tests=(--test gpu_kernels --test gpu_losses --test gpu_select --test train_step --test train_faults --test render_gpu
    --test train_gpu)
fi
results="$out/results.tsv"
: > "$results"
t_start=$(date +%s)

# run NAME LOG CMD...: runs CMD with its output in LOG, records status and seconds
run() {
  local name="$1" log="$2"; shift 2
  local t0 rc
  t0=$(date +%s)
  echo "gpu-check: $name" >&2
  "$@" > "$log" 2>&1
  rc=$?
  printf '%s\t%s\t%s\t%s\n' "$name" "$rc" "$(( $(date +%s) - t0 ))" "$log" >> "$results"
  [ "$rc" = 0 ] || echo "gpu-check: $name FAILED (exit $rc), see $log" >&2
  return 0
}

if [ "$build" = 1 ]; then
  run build "$out/build.log" nice -n 5 cargo build --release --workspace --all-targets
fi
run gpu_tests "$out/gpu_tests.log" cargo test --release -p nevstereo-field "${tests[@]}" -- --nocapture \
  --test-threads=1
for backend in cpu gpu; do
  for preset in peer cpu paper; do
    run "bench_${preset}_${backend}" "$out/bench_${preset}_${backend}.log" "$bin" --quiet bench field \
      --preset "$preset" --backend "$backend" --steps "$steps" --max-batch "$max_batch" --peer-rays "$peer_rays" --no-peer --json
  done
done
rm -rf "$out/demo"
run demo_gpu "$out/demo.log" "$bin" demo --preset "$demo_preset" --backend gpu "${demo_sets[@]}" \
  --out "$out/demo" --json
# the demo's refined field rendering its held-out views on the GPU (seconds and PSNR in its JSON)
rm -rf "$out/render"
run render_val_gpu "$out/render.log" "$bin" --quiet render "$out/demo/run/field" --data "$out/demo/run/poses" \
  --split val --backend gpu --out "$out/render" --json

python3 - "$results" "$out/summary.json" "$quick" "$(( $(date +%s) - t_start ))" <<'EOF'
import json, sys
results, dest, quick, total = sys.argv[1], sys.argv[2], sys.argv[3] == "1", int(sys.argv[4])
steps = {}
for line in open(results):
    name, rc, secs, log = line.rstrip("\n").split("\t")
    text = open(log, errors="replace").read()
    s = {"ok": rc == "0", "exit": int(rc), "seconds": int(secs), "log": log}
    last = [l for l in text.splitlines() if l.startswith("{")]
    if name.startswith("bench_") and last:
        try:
            j = json.loads(last[-1])
            k = next(iter(j))
            b = j[k]
            step = b.get("step", b)
            s.update({"samples_per_s": step.get("samples_per_s"), "median_step_s": step.get("median_step_s"),
                      "backend": b.get("backend"), "adapter": b.get("adapter"), "rays": step.get("rays")})
        except (ValueError, StopIteration, AttributeError) as e:
            s["parse_error"] = str(e)
    if name == "gpu_tests":
        s["adapters"] = sorted({l.split("adapter ", 1)[1].strip() for l in text.splitlines() if "adapter " in l})[:5]
        s["results"] = [l for l in text.splitlines() if l.startswith("test result")]
    if name == "render_val_gpu" and last:
        try:
            r = json.loads(last[-1])
            s.update({"views": r.get("rendered"), "render_seconds": r.get("seconds"), "mean_psnr": r.get("mean_psnr")})
        except ValueError as e:
            s["parse_error"] = str(e)
    if name == "demo_gpu":
        s["backend_lines"] = [l for l in text.splitlines() if "backend" in l][:6]
        if last:
            try:
                r = json.loads(last[-1])
                s["wall_seconds"] = r.get("total_seconds") or r.get("wall_s")
            except ValueError:
                pass
    steps[name] = s
for p in ("peer", "cpu", "paper"):
    c, g = steps.get(f"bench_{p}_cpu", {}), steps.get(f"bench_{p}_gpu", {})
    if c.get("samples_per_s") and g.get("samples_per_s"):
        steps[f"bench_{p}_gpu"]["speedup_vs_cpu"] = g["samples_per_s"] / c["samples_per_s"]
summary = {"quick": quick, "total_seconds": total, "all_ok": all(s["ok"] for s in steps.values()), "steps": steps}
json.dump(summary, open(dest, "w"), indent=1)
print(json.dumps({"all_ok": summary["all_ok"], "total_seconds": total, "summary": dest}))
sys.exit(0 if summary["all_ok"] else 1)
EOF
