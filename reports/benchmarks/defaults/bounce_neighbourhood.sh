#!/usr/bin/env bash
# The scripted bounce attack at 75 neighbouring settings, seed 0: how many episodes bounce, how many trip.
# Run from the repository root; AST_TOOLKIT names the command (default: ast-toolkit on the PATH).
set -euo pipefail
T=${AST_TOOLKIT:-ast-toolkit}
bounced=0; tripped=0
for p in 26 28 30 32 34; do for q in 12 13 14 15 16; do for s in 0.7 0.8 0.9; do
  out=$($T simulate --attack bounce --param push_h_ft=$p --param pull_h_ft=$q --param pull_s=$s --seed 0)
  grep -q "bounce at" <<<"$out" && bounced=$((bounced + 1))
  grep -q "monitor_trip at" <<<"$out" && tripped=$((tripped + 1))
done; done; done
echo "75 settings: $bounced bounced, $tripped tripped"
