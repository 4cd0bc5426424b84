#!/usr/bin/env bash
# The teacher's guide and the README show the browser test's own screenshots. After
# `cargo test --release --test browser` (which writes them to the target's scratch folder,
# CARGO_TARGET_TMPDIR), this copies them into docs/: the guide's seven steps, the classroom
# view, the mode, and the whole lab.
set -euo pipefail
cd "$(dirname "$0")/.."
# env: SRC (default the target's tmp folder), DEST (default docs)
TMP="${SRC:-${CARGO_TARGET_DIR:-target}/tmp}"
DEST="${DEST:-docs}"
mkdir -p "$DEST/teaching"
for k in 1 2 3 4 5 6 7; do cp "$TMP/guide-$k.png" "$DEST/teaching/guide-$k.png"; done
cp "$TMP/ui-classroom.png" "$DEST/teaching/classroom.png"
cp "$TMP/ui-mode.png" "$DEST/teaching/mode.png"
cp "$TMP/ui-e2e.png" "$DEST/lab.png"
echo "copied from $TMP to $DEST"
