#!/usr/bin/env bash
# Regenerate the committed example scenes (deterministic: same seeds -> identical files' contents).
# Usage: bash scenes/make_scenes.sh [SPCWARP]   (SPCWARP defaults to the `spcwarp` on PATH)
set -euo pipefail
cd "$(dirname "$0")"
SPCWARP=${1:-spcwarp}
# The committed scenes predate the three-axis default Sun azimuths: they keep the old two-axis set so
# that they stay byte-identical (tests compare them); new campaigns get the default.
OLD_SUN="--sun-azimuths 45,135,225,315"

# Itokawa-like rubble pile, 535 m, 10242 vertices; 12 global views of 256x256 (AMICA-like optics).
"$SPCWARP" scene make rubble-pile --out itokawa_like.usdc --overwrite --seed 1 --images 12 --image-size 256x256 $OLD_SUN

# Eros-like elongated cratered body, 2 km, 10242 vertices; 12 global views.
"$SPCWARP" scene make elongated --out eros_like.usdc --overwrite --seed 2 --images 12 --image-size 256x256 $OLD_SUN

# Lunar-style terrain patch, 160 m at 1 m vertex spacing; 12 views at 0.4 m/pixel from +z.
"$SPCWARP" scene make terrain --out lunar_patch.usdc --overwrite --seed 3 --size 160 --resolution 1 \
    --images 12 --image-size 256x256 --gsd 0.4 $OLD_SUN

# A tiny text stage (642 vertices, 4 views of 64x48) for smoke tests and reading by eye.
"$SPCWARP" scene make rubble-pile --out tiny_rubble.usda --overwrite --seed 4 --resolution 3 --images 4 --image-size 64x48 $OLD_SUN
