#!/usr/bin/env bash
# Screenshots of recordings in the real Rerun viewer, run headless, into docs/images/: seed 0 of the
# cart-pole upright, of a Table I cart-pole cell, of an aircraft cell and of the time-varying run,
# each as the viewer opens it on its experiment's blueprint file (`miac view`).
#
# Without a GPU the viewer renders on the CPU through Vulkan's lavapipe (Debian:
# `apt-get install mesa-vulkan-drivers`). `--screenshot-to` captures after a fixed number of frames,
# so each picture is checked: every solver's colour must cover part of it, which a blank window, the
# welcome screen or a layout without data would not.
#
# Usage: scripts/screenshots.sh [OUT_DIR]   (default docs/images)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/miac-bench/target}"
out="${1:-docs/images}"
mkdir -p "$out"

# The viewer must match the `rerun` crate (harness/src/record/mod.rs, VIEWER_VERSION); the same
# virtual environment as .ci/run.
viewer_version=0.36.3
viewer="$HOME/.cache/miac-bench/rerun-sdk-$viewer_version"
if [ ! -x "$viewer/bin/rerun" ]; then
    python3 -m venv "$viewer"
    "$viewer/bin/pip" install --quiet "rerun-sdk==$viewer_version"
fi
"$viewer/bin/rerun" analytics disable >/dev/null 2>&1 || true
if [ -z "${WGPU_BACKEND:-}" ] && ! ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1; then
    echo "error: no Vulkan driver; on Debian: apt-get install mesa-vulkan-drivers" >&2
    exit 1
fi
export WGPU_BACKEND="${WGPU_BACKEND:-vulkan}"

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# The dev profile, as CI builds it; one seed of each experiment.
cargo build -p harness --bin miac
miac="$CARGO_TARGET_DIR/debug/miac"

# shot EXPERIMENT IMAGE SOLVERS: records seed 0 of harness/experiments/EXPERIMENT.toml, takes the
# screenshot and checks that the first SOLVERS colours of the SVG palette appear in it.
shot() {
    local experiment="$1" image="$2" solvers="$3"
    local name
    name="$(sed -n 's/^name = "\(.*\)"/\1/p' "harness/experiments/$experiment.toml")"
    "$miac" run "harness/experiments/$experiment.toml" --seeds 1 --out "$work/results/$name" \
        --record "$work/recordings" >/dev/null
    local recording="$work/recordings/$name-seed-0.rrd" layout="$work/recordings/$name.rbl"
    # The viewer's own log would end up as notifications over the views: errors only. A port of
    # its own, so that a running viewer is not reused.
    RUST_LOG=error "$viewer/bin/rerun" --headless --port auto --hide-welcome-screen \
        --window-size 1600x1000 --screenshot-to "$work/$image" "$recording" "$layout" >/dev/null
    "$viewer/bin/python" - "$work/$image" "$out/$image" "$solvers" <<'EOF'
import sys

import numpy
from PIL import Image

source, target, solvers = sys.argv[1], sys.argv[2], int(sys.argv[3])
# The solver colours of harness/src/record/style.rs (plotters' blue, red, green, magenta, cyan).
palette = [(0, 0, 255), (255, 0, 0), (0, 255, 0), (255, 0, 255), (0, 255, 255)][:solvers]
image = Image.open(source).convert("RGB")
# The viewer draws at two pixels a point; the file keeps one, as a screen shows it.
image = image.resize((image.width // 2, image.height // 2), Image.LANCZOS)
pixels = numpy.asarray(image, dtype=numpy.int32)
for colour in palette:
    near = int((numpy.abs(pixels - colour).sum(axis=2) < 90).sum())
    # A few hundred pixels: the solver's lines in its plots, not a stray icon.
    if near < 300:
        sys.exit(f"{target}: only {near} pixels of solver colour {colour}; is the picture blank?")
# A palette of 256 colours keeps the picture sharp at a third of the size.
image.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
    target, optimize=True
)
print(f"{target}: {image.width}x{image.height}")
EOF
}

shot table2/cartpole-upright-full recording-cartpole-upright.png 4
shot table1/cartpole-full recording-table1-cartpole.png 3
shot table2/aircraft-full recording-aircraft.png 4
shot time-varying recording-time-varying.png 2
