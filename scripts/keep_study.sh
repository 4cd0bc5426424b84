#!/bin/bash
# Keep a study folder's finished tasks in the repository: each task's result.json (a few kB:
# its point, seed, figures and criteria) and the task list, so that `sweep run` resumes the
# study from them on a new machine (it skips a task whose result.json is there) and the tables
# can be rebuilt (scripts/song_table.py, scripts/ring_reeval.py). The bulky per-task series
# (plate.csv, seismogram.csv, spectra) stay in the study folder.
#
# usage: scripts/keep_study.sh STUDY_DIR KEPT_DIR     (e.g. /var/tmp/studies/song docs/study/song)
set -euo pipefail
src=$1
dst=$2
mkdir -p "$dst/tasks"
cp "$src/tasks.json" "$dst/tasks.json"
n=0
for r in "$src"/tasks/*/result.json; do
    [ -f "$r" ] || continue
    t=$(basename "$(dirname "$r")")
    mkdir -p "$dst/tasks/$t"
    cp "$r" "$dst/tasks/$t/result.json"
    n=$((n + 1))
done
echo "kept $n finished tasks of $src in $dst"
