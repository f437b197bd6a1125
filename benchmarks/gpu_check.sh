#!/usr/bin/env bash
# The GPU figures of the README's Performance section in one short run (about 5-8 minutes on an H100-class GPU):
# the real-size chain with random weights (timing does not depend on weight values) in bfloat16, channels-last, at
# 1024 px eager and compiled, and 2048 px in 1024 px tiles; then 1024 px with the contiguous layout and with
# diffusers' own upsamplers, to see what each default is worth there. Each run records the GPU's name in its JSON.
#
#   bash benchmarks/gpu_check.sh [OUT_DIR]        # OUT_DIR defaults to $OUT, else ./gpu_figures
#
# On a machine without diffusers (a bare CUDA image that cannot reach an index), put its wheel and those of the
# project's other pure-Python dependencies in ./wheels first (`pip download diffusers --no-deps -d wheels`); they are
# installed from there without reaching any index.
set -euo pipefail
out="${1:-${OUT:-gpu_figures}}"
mkdir -p "$out"
python=${PYTHON:-python3}
if [ -d wheels ]; then
    "$python" -m pip install --quiet --no-index --no-deps wheels/*.whl
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.csv"
"$python" -c "import torch; print('torch', torch.__version__, torch.cuda.get_device_name())" | tee "$out/torch.txt"

bench() {
    local name=$1
    shift
    echo "== $name: $*"
    "$python" benchmarks/bench_pipeline.py --device cuda --dtype bfloat16 --json "$out/$name.json" "$@" 2>&1 |
        grep -v "it/s\]" | tee "$out/$name.txt"
}

bench eager_512_1024 --sizes 512 1024 --repeats 3
bench compiled_1024 --sizes 1024 --repeats 3 --compile
bench tiled_2048 --sizes 2048 --tiled 1024 --batch-size 4 --repeats 2
bench contiguous_1024 --sizes 1024 --repeats 3 --memory-format contiguous
bench plain_upsampling_1024 --sizes 1024 --repeats 3 --no-fast-upsampling
