#!/usr/bin/env bash
# The one prepared GPU check: the env benchmark at 1024-16384 envs on CUDA and a short
# training on train.device=cuda, in float32 and bfloat16, with the card's name. Never part of tests or CI.
#
#   bash benchmarks/gpu_check.sh                 # on a machine with a CUDA GPU; writes $OUT or gpu_check/
#   DEVICE=cpu SIZES="128 256" FRAMES=16384 bash benchmarks/gpu_check.sh   # a smoke test of the script on CPU
#
# Each step's output goes to its own file under $OUT; a failed step is recorded and the next one runs.
set -uo pipefail
cd "$(dirname "$0")/.."
DEVICE=${DEVICE:-cuda}
SIZES=${SIZES:-1024 4096 16384}
FRAMES=${FRAMES:-262144}
OUT=${OUT:-gpu_check}
mkdir -p "$OUT"
py=${PYTHON:-python}

step() {  # step NAME COMMAND...: run, keep stdout+stderr in $OUT/NAME.txt, note the exit status
  local name=$1; shift
  echo "== $name: $*"
  "$@" > "$OUT/$name.txt" 2>&1
  echo "rc=$?" >> "$OUT/$name.txt"
  tail -n 12 "$OUT/$name.txt"
}

step device $py -c "import torch; print(torch.__version__, torch.version.cuda); \
print(torch.cuda.get_device_name(0) if torch.cuda.is_available() else 'no CUDA device')"
command -v nvidia-smi > /dev/null && nvidia-smi -L > "$OUT/nvidia_smi.txt" 2>&1
# shellcheck disable=SC2086
step env $py benchmarks/env_throughput.py --device "$DEVICE" --num-envs $SIZES --seconds 5 --fixed-pool \
  --skip-generation --json "$OUT/env.json"
# the next pool generated in a background thread while the GPU steps (map.prefetch_thread=true) against
# the default, generated when needed on the CPU's threads
# shellcheck disable=SC2086
step env_prefetch $py benchmarks/env_throughput.py --device "$DEVICE" --num-envs $SIZES --seconds 5 \
  --skip-generation --override map.prefetch_thread=true --json "$OUT/env_prefetch.json"
for precision in fp32 bf16; do
  step "train_$precision" $py benchmarks/train_throughput.py --batches 4 "train.device=$DEVICE" \
    "train.precision=$precision" train.num_envs=1024 train.frames_per_batch=65536 algo.minibatch_size=8192
  step "train_cli_$precision" $py train.py "train.device=$DEVICE" "train.precision=$precision" \
    "train.total_frames=$FRAMES" train.eval_every=0 train.eval_episodes=64 train.progress=lines \
    "hydra.run.dir=$OUT/run_$precision"
done
echo "results in $OUT/"
