#!/usr/bin/env bash
# Validation runs of a checkpoint of hybrid_symmetric's recipe (or another) beside hybrid.pt's
# (eval.seed=777, never the test worlds): alone and with both escapes and the 8 views, on the three
# families (200 worlds each) and random 50 x 50 (500).
# Usage: bash results/validation/symmetry/trained.sh <checkpoint> <name>
set -euo pipefail
cd "$(dirname "$0")/../../.."
V="python eval.py eval.progress=false eval.seed=777 env.dynamic_density=0.01 policy=ppo checkpoint=$1"
A="eval.escape_after=40 eval.escape_cycle=20 eval.symmetry=dihedral"
for m in maze rooms warehouse random; do
  if [[ $m == random ]]; then W="map=random"; else W="map=$m eval.episodes=200 eval.pool_size=200"; fi
  D=results/validation/symmetry/$m
  $V $W hydra.run.dir=$D/$2
  $V $W $A hydra.run.dir=$D/${2}_esc40_cycle20_dihedral
done
