#!/usr/bin/env bash
# Regenerate every eval.json under results/ from the shipped models (models/*.pt) and the classical
# policies, then the README tables. Usage: bash results/evaluate_all.sh [section ...]
# Sections: dynamic50 static50 noguid50 dynamic100 movingai speed ablations sweeps layouts_classical
# layouts escape cycle symmetry tables (default: all; `tables` regenerates every table and figure from the committed eval.json
# files alone). Each eval.json also records the exact command that produced it ("command").
set -euo pipefail
cd "$(dirname "$0")/.."
E="python eval.py eval.progress=false"
EM="python eval.py -m eval.progress=false"  # a multirun: Hydra takes -m before the overrides
sections=("${@:-dynamic50 static50 noguid50 dynamic100 movingai speed ablations sweeps layouts_classical layouts escape cycle symmetry tables}")
sections=(${sections[@]})
# Learned models are scored on the worlds named here, whatever map and traffic they were trained on
# (hybrid.pt was trained on the map-family mixture: without $R it would be scored on that mixture).
R="map=random env.dynamic_density=0.01"
has() { for s in "${sections[@]}"; do [[ $s == "$1" ]] && return 0; done; return 1; }
rep() { python -m hybridnav.evaluation.report "$@" > /dev/null; }
sweep_table() {  # the sweep's table in docs/results.md and its figure, from results/sweeps/$1
  rep "results/sweeps/$1" --sweep --out "docs/figures/sweep_$1" --readme docs/results.md --section "sweep_$1"
}

if has dynamic50; then  # the 500 never-seen 50x50 dynamic worlds (eval.seed=12345)
  for p in astar astar_replan reactive fov_replan random; do
    $E policy=$p hydra.run.dir=results/dynamic50/$p
  done
  for m in hybrid_paper hybrid hybrid_shielded; do
    $E $R policy=ppo checkpoint=models/$m.pt hydra.run.dir=results/dynamic50/$m
    $E $R policy=ppo checkpoint=models/$m.pt eval.actions=sample hydra.run.dir=results/dynamic50/${m}_sampled
  done
  # hybrid.pt with both escapes and the 8 views (the symmetry section's configuration)
  $E $R policy=ppo checkpoint=models/hybrid.pt eval.escape_after=40 eval.escape_cycle=20 eval.symmetry=dihedral \
    hydra.run.dir=results/dynamic50/hybrid_dihedral
fi
if has static50; then  # Table I row 1: static worlds
  $E env=static policy=ppo checkpoint=models/static.pt hydra.run.dir=results/static50/static
  $E env=static policy=astar hydra.run.dir=results/static50/astar
fi
if has noguid50; then  # Table I row 2: dynamic worlds, no guidance
  $E guidance=off policy=ppo checkpoint=models/no_guidance.pt hydra.run.dir=results/noguid50/no_guidance
fi
if has dynamic100; then  # 100x100 random maps (1 % moving obstacles = 100), never trained on
  M="map.height=100 map.width=100 eval.episodes=200 eval.pool_size=200"
  for m in hybrid_random hybrid hybrid_shielded; do
    $E $R $M policy=ppo checkpoint=models/$m.pt hydra.run.dir=results/dynamic100/$m
  done
  M2="map.height=200 map.width=200 eval.episodes=32 eval.pool_size=32 eval.num_envs=32"
  $E $R $M2 policy=ppo checkpoint=models/hybrid.pt hydra.run.dir=results/dynamic200/hybrid
  $E $M policy=astar_replan hydra.run.dir=results/dynamic100/astar_replan
  $E $M policy=astar hydra.run.dir=results/dynamic100/astar
fi
if has movingai; then  # the eight real MovingAI maps, never trained on: the models trained on random maps
  for f in data/movingai/*.map; do
    n=$(basename "$f" .map)
    M="map=movingai map.path=$f eval.episodes=100 eval.pool_size=100"
    $E $M env.dynamic_density=0.01 policy=ppo checkpoint=models/hybrid_random.pt \
      hydra.run.dir=results/movingai/$n/hybrid_random
    $E $M policy=ppo checkpoint=models/hybrid_random_shielded.pt hydra.run.dir=results/movingai/$n/hybrid_random_shielded
    $E $M policy=astar_replan hydra.run.dir=results/movingai/$n/astar_replan
  done
fi
if has speed; then  # decision time per step vs map size (G2RL's argument)
  for s in 50 100 200; do
    M="map.height=$s map.width=$s eval.episodes=32 eval.pool_size=32 eval.num_envs=32"
    $E $R $M policy=ppo checkpoint=models/hybrid.pt hydra.run.dir=results/speed/${s}x${s}/hybrid
    $E $M policy=astar_replan hydra.run.dir=results/speed/${s}x${s}/astar_replan
  done
fi
if has ablations; then  # scored after hybrid_random.pt's MovingAI breakdown was seen: not counted toward targets
  m=hybrid_dense_imitation
  $E policy=ppo checkpoint=models/$m.pt hydra.run.dir=results/ablations/dynamic50/$m
  for f in data/movingai/*.map; do
    n=$(basename "$f" .map)
    $E map=movingai map.path=$f eval.episodes=100 eval.pool_size=100 policy=ppo checkpoint=models/$m.pt \
      hydra.run.dir=results/ablations/movingai/$n/$m
  done
fi
if has sweeps; then  # success against the densities: one multirun per policy and key (docs/results.md)
  for sw in "dynamic_density 200 map=random env.dynamic_density=0.005,0.01,0.02,0.03,0.05" \
    "static_density 100 $R map.static_density=0.1,0.2,0.3"; do
    read -r name n values <<< "$sw"  # the sweep's name, its episodes per point, its keys
    for p in astar astar_replan fov_replan hybrid_paper hybrid_random hybrid; do
      case $p in hybrid*) pol="policy=ppo checkpoint=models/$p.pt" ;; *) pol="policy=$p" ;; esac
      rm -rf "results/sweeps/$name/$p"
      $EM $pol $values eval.episodes=$n eval.pool_size=$n hydra.sweep.dir="results/sweeps/$name/$p"
    done
    has tables || sweep_table "$name"  # else the tables section draws it
  done
fi
if has layouts_classical; then  # the map families (test seed) and the MovingAI maps: the local replanners
  for fam in maze rooms warehouse; do
    M="map=$fam eval.episodes=200 eval.pool_size=200"
    for p in astar_replan fov_replan goal_replan field_replan; do
      $E $M policy=$p hydra.run.dir=results/layouts/$fam/$p
    done
  done
  $E map=random policy=field_replan hydra.run.dir=results/layouts/random50/field_replan
  for f in data/movingai/*.map; do
    n=$(basename "$f" .map)
    M="map=movingai map.path=$f eval.episodes=100 eval.pool_size=100"
    for p in fov_replan goal_replan field_replan; do
      $E $M policy=$p hydra.run.dir=results/layouts/movingai/$n/$p
    done
  done
fi
on_layouts() {  # $1: the run dirs' name; the rest: eval overrides. The eight MovingAI maps, the families
  local name=$1
  shift
  for f in data/movingai/*.map; do
    n=$(basename "$f" .map)
    $E "$@" map=movingai map.path=$f eval.episodes=100 eval.pool_size=100 \
      hydra.run.dir=results/layouts/movingai/$n/$name
  done
  for fam in maze rooms warehouse; do
    $E "$@" map=$fam eval.episodes=200 eval.pool_size=200 hydra.run.dir=results/layouts/$fam/$name
  done
}
escape() {  # the frozen-obstacle escape (eval.escape_after=40): the two models, field_replan on the families
  X="eval.escape_after=40"
  for m in hybrid hybrid_shielded; do
    L="policy=ppo checkpoint=models/$m.pt env.dynamic_density=0.01 $X"
    on_layouts ${m}_escape $L
    $E $L map=random hydra.run.dir=results/layouts/random50/${m}_escape
  done
  for fam in maze rooms warehouse; do
    $E map=$fam eval.episodes=200 eval.pool_size=200 policy=field_replan $X \
      hydra.run.dir=results/layouts/$fam/field_replan_escape
  done
}
if has layouts; then  # the models trained on map=mix on the map families, the MovingAI maps and 50x50
  for m in hybrid_layouts hybrid_layouts_shielded hybrid hybrid_shielded hybrid_symmetric; do
    L="policy=ppo checkpoint=models/$m.pt env.dynamic_density=0.01"
    on_layouts $m $L
    case $m in  # hybrid and hybrid_shielded on random 50x50: their results/dynamic50/ runs
      hybrid_layouts* | hybrid_symmetric) $E $L map=random hydra.run.dir=results/layouts/random50/$m ;;
    esac
  done
  for m in hybrid_random hybrid_random_shielded; do  # the models trained on random maps alone
    L="policy=ppo checkpoint=models/$m.pt env.dynamic_density=0.01"
    for fam in maze rooms warehouse; do
      $E $L map=$fam eval.episodes=200 eval.pool_size=200 hydra.run.dir=results/layouts/$fam/$m
    done
    $E $L map=random hydra.run.dir=results/layouts/random50/$m
  done
fi
if has escape; then escape; fi
if has cycle; then  # hybrid.pt with both escapes (eval.escape_after=40 eval.escape_cycle=20)
  L="policy=ppo checkpoint=models/hybrid.pt env.dynamic_density=0.01 eval.escape_after=40 eval.escape_cycle=20"
  on_layouts hybrid_cycle $L
  $E $L map=random hydra.run.dir=results/layouts/random50/hybrid_cycle
fi
if has symmetry; then  # hybrid.pt with both escapes and its scores averaged over the 8 views (eval.symmetry)
  L="policy=ppo checkpoint=models/hybrid.pt env.dynamic_density=0.01 eval.escape_after=40 eval.escape_cycle=20"
  L="$L eval.symmetry=dihedral"
  on_layouts hybrid_dihedral $L
  $E $L map=random hydra.run.dir=results/layouts/random50/hybrid_dihedral
fi
if has tables; then  # every table between results markers, and its figure, from the eval.json files
  D="--readme docs/results.md --dir-labels"
  tmp=$(mktemp -d)
  rep results/dynamic50 --readme README.md --dir-labels --section dynamic50 --out docs/figures/compare_dynamic50
  rep results/static50/static results/static50/astar results/noguid50 results/dynamic50/hybrid_paper \
    results/dynamic50/astar $D --section table1 --out docs/figures/table1 --title "Table I, reproduced"
  rep results/seeds/dynamic50 $D --section seeds --out docs/figures/seeds
  for pair in "layouts_seed2 seeds_layouts" "hybrid seeds_hybrid" "hybrid_shielded seeds_hybrid_shielded"; do
    read -r dir section <<< "$pair"  # results/seeds/<dir>, its section of docs/results.md
    rep "results/seeds/$dir/random50" "results/seeds/$dir/movingai" $D --section "$section" --out "$tmp/$section"
  done
  rep results/dynamic100 $D --section dynamic100 --out docs/figures/compare_dynamic100
  rep results/movingai $D --section movingai --out docs/figures/compare_movingai
  rep results/layouts/maze results/layouts/rooms results/layouts/warehouse results/layouts/random50 \
    results/dynamic50/hybrid results/dynamic50/hybrid_shielded $D --section layouts_families \
    --out docs/figures/compare_layouts_families
  rep results/layouts/movingai results/movingai --sweep map.path --readme docs/results.md \
    --section layouts_movingai_summary --out "$tmp/layouts_movingai_summary"
  rep results/layouts/movingai $D --section layouts_movingai --out docs/figures/compare_layouts_movingai
  rep results/speed/50x50 results/speed/100x100 results/speed/200x200 $D --section speed \
    --out docs/figures/speed
  rep results/diagnosis $D --section diagnosis --out docs/figures/diagnosis
  for name in dynamic_density static_density; do sweep_table "$name"; done
  rm -rf "$tmp"
fi
