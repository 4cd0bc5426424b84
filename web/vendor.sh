#!/usr/bin/env bash
# Refresh the vendored libraries in ../static/vendor from the npm registry, as released:
#   three.js → ../static/vendor/three   (three.module.min.js, three.core.min.js, OrbitControls.js, LICENSE)
#   uPlot    → ../static/vendor/uplot   (uPlot.esm.js, uPlot.min.css, LICENSE)
# Usage: vendor.sh [THREE_VERSION] [UPLOT_VERSION]   (defaults: the versions the page is made for)
set -euo pipefail
THREE_VERSION="${1:-0.171.0}"
UPLOT_VERSION="${2:-1.6.32}"
HERE="$(cd "$(dirname "$0")" && pwd)"
TMP="$(mktemp -d)"; trap 'rm -rf "$TMP"' EXIT
cd "$TMP"

npm pack "three@$THREE_VERSION" >/dev/null
mkdir three && tar xzf "three-$THREE_VERSION.tgz" -C three
DEST="$HERE/../static/vendor/three"
mkdir -p "$DEST"
cp three/package/build/three.module.min.js three/package/build/three.core.min.js \
   three/package/examples/jsm/controls/OrbitControls.js three/package/LICENSE "$DEST/"
echo "three.js $THREE_VERSION → $DEST"

npm pack "uplot@$UPLOT_VERSION" >/dev/null
mkdir uplot && tar xzf "uplot-$UPLOT_VERSION.tgz" -C uplot
DEST="$HERE/../static/vendor/uplot"
mkdir -p "$DEST"
cp uplot/package/dist/uPlot.esm.js uplot/package/dist/uPlot.min.css uplot/package/LICENSE "$DEST/"
echo "uPlot $UPLOT_VERSION → $DEST"
