#!/usr/bin/env bash
# Refresh the vendored three.js in ../static/vendor/three from the npm registry.
set -euo pipefail
VERSION="${1:-0.171.0}"
HERE="$(cd "$(dirname "$0")" && pwd)"
TMP="$(mktemp -d)"; trap 'rm -rf "$TMP"' EXIT
cd "$TMP"
npm pack "three@$VERSION" >/dev/null
tar xzf "three-$VERSION.tgz"
DEST="$HERE/../static/vendor/three"
mkdir -p "$DEST"
cp package/build/three.module.min.js package/build/three.core.min.js \
   package/examples/jsm/controls/OrbitControls.js package/LICENSE "$DEST/"
echo "three.js $VERSION → $DEST"
