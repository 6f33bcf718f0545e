#!/bin/sh
# Instructions per step of a generated Rust controller with an estimator against the same
# code handed the state part [x̂; d̂] (the filter's call cut out), under callgrind:
# deterministic, unlike a timer on a loaded machine. Needs valgrind, rustc and a built
# mpc-gen (cargo build --release -p mpc-codegen). Usage, from the repository's root:
#   sh bench/icount/run.sh examples/servo_load.yaml examples/dc_motor_speed.yaml
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
bin=${MPC_GEN:-$root/target/release/mpc-gen}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
count() { valgrind --tool=callgrind --callgrind-out-file=/dev/null "$@" 2>&1 | sed -n 's/.*Collected : //p'; }
printf '| spec | with estimator | given [x̂; d̂] | ratio |\n|---|---|---|---|\n'
for spec in "$@"; do
    name=$(sed -n 's/^name: *\([a-z0-9_]*\).*/\1/p' "$spec")
    "$bin" "$spec" -o "$work/gen" --lang rust --force >/dev/null
    cp "$work/gen/$name.rs" "$work/est.rs"
    sed -e 's/meas: &\[Real; NY\], r: &\[Real; WINDOW\]) -> (\[Real; NU\], i32) {/meas: \&[Real; NS], r: \&[Real; WINDOW]) -> ([Real; NU], i32) {/' \
        -e 's/self.state_part(meas);//' -e 's/let xs = self.xs;/let xs = *meas;/' \
        "$work/est.rs" >"$work/gx.rs"
    cp "$here/driver.rs" "$work/driver.rs"
    rustc -O --edition 2021 "$work/driver.rs" -o "$work/driver" 2>/dev/null
    steps=$("$work/driver" none)
    base=$(count "$work/driver" none)
    a=$(count "$work/driver" est)
    b=$(count "$work/driver" gx)
    awk -v n="$name" -v s="$steps" -v z="$base" -v a="$a" -v b="$b" 'BEGIN {
        ia = (a - z) / s; ib = (b - z) / s;
        printf "| %s | %.0f | %.0f | %.3f |\n", n, ia, ib, ia / ib }'
done
