#!/usr/bin/env bash
# Times N render requests to `nevstereo view` with curl: the first camera of a data set's transforms.json, scaled
# to W x H, sent N times to POST /render; prints each request's seconds, then the median and the slowest wall
# time and the server's CPU seconds per request (user + system, from /proc: on a shared machine the wall time
# waits for the cores, the CPU time does not).
# usage: scripts/bench-view.sh CKPT DATA [N=20] [W=160] [H=120]   (NEVSTEREO=path/to/nevstereo to pick the binary)
set -euo pipefail
bin=${NEVSTEREO:-target/release/nevstereo}
ckpt=$1 data=$2 n=${3:-20} w=${4:-160} h=${5:-120}
body=$(python3 - "$data/transforms.json" "$w" "$h" <<'PY'
import json, sys
t = json.load(open(sys.argv[1])); w, h = int(sys.argv[2]), int(sys.argv[3])
f = t["frames"][0]; m = f["transform_matrix"]
W, H = f.get("w", t["w"]), f.get("h", t["h"])
fx, fy, cx, cy = (f.get(k, t[k]) for k in ("fl_x", "fl_y", "cx", "cy"))
# OpenGL camera axes (y up, z back) -> OpenCV (y down, z forward): flip the y and z columns
c2w = [m[r][c] * (-1 if c in (1, 2) else 1) for r in range(4) for c in range(4)]
sx, sy = w / W, h / H
print(json.dumps({"c2w": c2w, "fx": fx * sx, "fy": fy * sy, "cx": cx * sx, "cy": cy * sy, "width": w, "height": h}))
PY
)
log=$(mktemp)
"$bin" --quiet view "$ckpt" --data "$data" --bind 127.0.0.1:0 > "$log" &
pid=$!
trap 'kill $pid 2>/dev/null || true; rm -f "$log"' EXIT
for _ in $(seq 100); do grep -q http "$log" && break; sleep 0.1; done
url=$(head -1 "$log")
cpu() { awk -v t="$(getconf CLK_TCK)" '{printf "%.3f", ($14 + $15) / t}' "/proc/$pid/stat"; }
curl -sS -o /dev/null -X POST --data "$body" "${url}render"  # one warm-up request
c0=$(cpu)
times=()
for _ in $(seq "$n"); do
  times+=("$(curl -sS -o /dev/null -w '%{time_total}' -X POST --data "$body" "${url}render")")
done
printf '%s\n' "${times[@]}"
c1=$(cpu)
echo "server CPU per request: $(awk -v a="$c0" -v b="$c1" -v n="$n" 'BEGIN {printf "%.3f", (b - a) / n}') s on $(nproc) cores"
printf '%s\n' "${times[@]}" | sort -g | awk '{a[NR]=$1} END {printf "requests %d, %dx%d: median %.3f s, slowest %.3f s\n", NR, '"$w"', '"$h"', a[int((NR+1)/2)], a[NR]}'
