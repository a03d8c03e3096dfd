#!/usr/bin/env bash
# The host-dependent tests again under capped instruction sets, so that one
# host also holds the paths the smaller host kinds run (a test asserts on
# features, never on a CPU's name): the trainer's kernels at AVX2 and
# portable (ICRL_MAX_ISA), and tract on its own choice (AVX-512 where the
# host has it) and on AVX without FMA, AVX-512 or VNNI (TRACT_CPU_ISA);
# the runtime's own decoder on its portable body (ICRL_MAX_ISA=portable)
# and against tract on each of tract's choices.
# Run by tools/test.sh after `cargo test --workspace`, whose test binaries it
# runs again as they are (a `cargo test -p` would resolve features anew and
# rebuild for minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
# package:target pairs, target `lib` for the library's unit tests.
binaries() {
  cargo test --workspace --no-run --message-format=json 2>/dev/null | python3 -c '
import json, sys
want = set(sys.argv[1:])
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") != "compiler-artifact" or not m.get("executable") or not m["profile"]["test"]:
        continue
    # "path+file:///.../kernels#icrl-kernels@0.1.0", or "...#0.1.0" when the
    # package is named after its folder.
    where, _, tail = m["package_id"].partition("#")
    name = tail.split("@")[0] if "@" in tail else where.rstrip("/").rsplit("/", 1)[-1]
    kind = "lib" if "lib" in m["target"]["kind"] else m["target"]["name"]
    if f"{name}:{kind}" in want:
        print(m["executable"])
' "$@"
}
run_all() {
  local n=0
  for exe in $(binaries "${@:2}"); do
    env "$1" "$exe" -q
    n=$((n + 1))
  done
  [ "$n" -eq $(($# - 1)) ] || { echo "isa-caps: found $n of $(($# - 1)) test binaries for $*" >&2; exit 1; }
}
for cap in avx2 portable; do
  echo "== ICRL_MAX_ISA=$cap: the trainer's kernels and fused passes"
  run_all "ICRL_MAX_ISA=$cap" icrl-kernels:lib icrl-trainer:fused_against_plain
done
echo "== ICRL_MAX_ISA=portable: the runtime's own decoder without FMA"
run_all ICRL_MAX_ISA=portable icrl-runtime:native_decoder icrl-runtime:lib
echo "== ICRL_TRACT_KERNELS=host: tract's own kernel choice"
run_all ICRL_TRACT_KERNELS=host icrl-runtime:kernels icrl-runtime:runtime icrl-runtime:native_decoder
echo "== TRACT_CPU_ISA: AVX only (no FMA, AVX-512 or VNNI)"
run_all TRACT_CPU_ISA=-avx512f,-avx512vnni,-avx512fp16,-avxvnni,-fma icrl-runtime:kernels icrl-runtime:runtime icrl-runtime:native_decoder
