#!/usr/bin/env bash
# Behaviour before and after a change: the fingerprint (fingerprint.py) of two commits, each from its own
# checkout, run one after the other with the same installed packages. Prints both and whether they are equal;
# exits 1 where they differ. Usage, from the repository root: bash results/behaviour/compare.sh BASE [HEAD]
# (HEAD defaults to the working tree).
set -euo pipefail
BASE=${1:?usage: compare.sh BASE [HEAD]}
HEAD=${2:-}
SCRATCH=$(mktemp -d)
trap 'git worktree remove --force "$SCRATCH/base" >/dev/null 2>&1 || true;
      [ -n "$HEAD" ] && git worktree remove --force "$SCRATCH/head" >/dev/null 2>&1 || true; rm -rf "$SCRATCH"' EXIT
FINGERPRINT="$PWD/results/behaviour/fingerprint.py"
git worktree add --detach -q "$SCRATCH/base" "$BASE"
HEAD_TREE=$PWD
if [ -n "$HEAD" ]; then git worktree add --detach -q "$SCRATCH/head" "$HEAD"; HEAD_TREE=$SCRATCH/head; fi
(cd "$SCRATCH" && PYTHONPATH="$SCRATCH/base" python "$FINGERPRINT") > "$SCRATCH/base.json"
(cd "$SCRATCH" && PYTHONPATH="$HEAD_TREE" python "$FINGERPRINT") > "$SCRATCH/head.json"
echo "base $(git rev-parse --short "$BASE"):"; cat "$SCRATCH/base.json"
echo "head ${HEAD:-working tree}:"; cat "$SCRATCH/head.json"
if cmp -s "$SCRATCH/base.json" "$SCRATCH/head.json"; then echo "identical"; else echo "DIFFERENT"; exit 1; fi
