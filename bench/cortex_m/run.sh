#!/bin/sh
# Instructions per step, flash, RAM and accuracy of mpc-gen's f32 controller and of DAQP
# 0.11.0 (single precision) on an emulated Cortex-M4F, in one run: the table of
# BENCHMARKS.md, "On the target: Cortex-M4F under qemu".
#
# Usage, from anywhere (the four standard examples when no spec is given):
#
#   sh bench/cortex_m/run.sh [spec.yaml...]
#
#   OPT=O2 sh bench/cortex_m/run.sh      optimisation level of both programs (default Os)
#   DAQP_SRC=DIR                         DAQP 0.11.0's include/ and src/ (default: fetched
#                                        by bench/fetch_daqp.sh into target/daqp-0.11.0)
#   OUT=DIR                              build folders, steps.csv per example, table.md
#                                        (default target/cortex_m_bench)
#   DAQP_CFLAGS="-f..."                  extra flags for DAQP's sources only
#
# Needs arm-none-eabi-gcc with newlib (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi),
# qemu-system-arm, cargo, and pip for the first fetch of DAQP. What it does (details in
# bench/cortex_m/main.rs): the f64 reference engine's closed loop of each spec on the
# host, replayed on the target (x(k) and the reference window as floats) to the
# controller's f32 C (examples/cortex_m/measure.c) and to DAQP's field form of the same QP
# (bench/cortex_m/daqp_step.c, daqp_main.c: θ-map + daqp_update_ldp + daqp_solve,
# warm-started), both built with arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb
# -mfpu=fpv4-sp-d16 -mfloat-abi=hard -ffp-contract=off and run under
# qemu-system-arm -M mps2-an386 -icount shift=0, SysTick counting the instructions of
# each step (to +-40). About 2 minutes for the four examples.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
cd "$root"
for tool in arm-none-eabi-gcc qemu-system-arm cargo; do
    command -v "$tool" >/dev/null 2>&1 || {
        echo "run.sh: $tool is not installed (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)" >&2
        exit 1
    }
done
if [ -z "${DAQP_SRC:-}" ]; then
    DAQP_SRC=$(sh bench/fetch_daqp.sh "${CARGO_TARGET_DIR:-target}/daqp-0.11.0" | sed -n 's/^export DAQP_SRC=//p')
fi
if [ "$#" -eq 0 ]; then
    set -- examples/afti16.yaml examples/dc_servo.yaml examples/quadcopter.yaml examples/oscillating_masses.yaml
fi
extra=""
for f in ${DAQP_CFLAGS:-}; do
    extra="$extra --daqp-cflag $f"
done
cargo build --release -q -p mpc-bench --bin cortex-m-bench
# shellcheck disable=SC2086
exec "${CARGO_TARGET_DIR:-target}/release/cortex-m-bench" --daqp "$DAQP_SRC" \
    --out "${OUT:-${CARGO_TARGET_DIR:-target}/cortex_m_bench}" --opt "${OPT:-Os}" $extra "$@"
