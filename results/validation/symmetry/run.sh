#!/usr/bin/env bash
# The validation runs that chose eval.symmetry for hybrid.pt (eval.seed=777, never the test worlds):
# the model alone and with both escapes, with the flips (4) and the dihedral (8) views, on the three
# families (200 worlds each) and random 50 x 50 (500). The escape 40 / cycle 20 runs without views are
# results/validation/escape_cycle/*/hybrid_esc40_cycle20. Usage: bash results/validation/symmetry/run.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
V="python eval.py eval.progress=false eval.seed=777 env.dynamic_density=0.01 policy=ppo checkpoint=models/hybrid.pt"
B="eval.escape_after=40 eval.escape_cycle=20"
for m in maze rooms warehouse random; do
  if [[ $m == random ]]; then W="map=random"; else W="map=$m eval.episodes=200 eval.pool_size=200"; fi
  D=results/validation/symmetry/$m
  $V $W hydra.run.dir=$D/hybrid
  $V $W eval.symmetry=flips hydra.run.dir=$D/hybrid_flips
  $V $W eval.symmetry=dihedral hydra.run.dir=$D/hybrid_dihedral
  $V $W $B eval.symmetry=flips hydra.run.dir=$D/hybrid_esc40_cycle20_flips
  $V $W $B eval.symmetry=dihedral hydra.run.dir=$D/hybrid_esc40_cycle20_dihedral
done
