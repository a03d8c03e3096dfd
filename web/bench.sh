#!/usr/bin/env bash
# The web page's benchmark: download size as served with gzip, load to first
# written character in headless Chromium, and one write (demo, one-shot and
# zero-shot rollouts) in the page against the native runtime, medians, with
# the CPU named. Needs web/pkg (web/build.sh), Chromium and web/node_modules.
# Usage: bash web/bench.sh [OUT.json]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
node web/tests/bench.mjs > "$tmp/page.json"
cargo run -q -p icrl-web --example native_write -- "$tmp/page.json" > "$tmp/native.json"
python3 - "$tmp/page.json" "$tmp/native.json" "${1:-}" <<'PY'
import json, platform, sys
page, native = (json.load(open(p)) for p in sys.argv[1:3])
info = dict(l.split(":", 1) for l in open("/proc/cpuinfo").read().split("\n\n")[0].splitlines() if ":" in l)
info = {k.strip(): v.strip() for k, v in info.items()}
cpu = f'{info.get("model name", platform.processor())} (family {info.get("cpu family")} model {info.get("model")})'
flags = next((l for l in open("/proc/cpuinfo") if l.startswith("flags")), "")
isa = "AVX-512" if " avx512f" in flags else "AVX2" if " avx2" in flags else "SSE"
out = {
    "cpu": cpu, "native_isa": isa, "chromium": page["chromium"],
    "download_gzip_mb": page["download_gzip_bytes"] / 1e6,
    "sizes": page["sizes"],
    "load_to_first_written_ms_median": page["load_to_first_written_ms_median"],
    "loads": page["loads"],
    "page_write_ms_median": page["write_ms_median"],
    "native_write_ms_median": native["write_ms_median"],
    "page_over_native": page["write_ms_median"] / native["write_ms_median"],
}
print(json.dumps(out, indent=2))
if sys.argv[3]:
    with open(sys.argv[3] + ".tmp", "w") as f:
        json.dump(out, f, indent=2)
    import os
    os.replace(sys.argv[3] + ".tmp", sys.argv[3])
PY
