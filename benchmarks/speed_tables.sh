#!/usr/bin/env bash
# Every speed table that docs/speed.md cites, regenerated in one go on this machine, into one folder:
#
#     bash benchmarks/speed_tables.sh benchmarks/results/<cpu>   # e.g. amd-epyc, or . for the Xeon's
#
# with the rounds the committed tables used. About 30–40 minutes on 2 cores. Run nothing else heavy
# meanwhile: two heavy processes on 2 cores slow each other 10–50×, and every table records only the
# machine, not what else ran on it. bf16 rows appear where the CPU multiplies natively in bf16.
set -euo pipefail
if [[ $# -ne 1 ]]; then
    echo "usage: bash benchmarks/speed_tables.sh <folder under benchmarks/results>" >&2
    exit 2
fi
out=$1
lscpu | grep -m1 "Model name" >&2
python benchmarks/equinn_speed.py --rounds 60 --out "$out/equinn_speed.md"
python benchmarks/fourier_update.py --rounds 5 --out "$out/fourier_update.md"
python benchmarks/field_multiple.py --rounds 9 --out "$out/field_multiple.md"
python benchmarks/conv_layout.py --rounds 5 --out "$out/conv_layout.md"
python benchmarks/dreamer_speed.py --rounds 5 --out "$out/dreamer_speed.md"
python benchmarks/train_profile.py --task cartpole_swingup --steps 600 --out "$out/train_profile.md"
