#!/bin/sh
# Step time of `terminal: tracking` against the same controller with `terminal: invariant`
# (BENCHMARKS.md, "Tracking"), on the steps where both are feasible. For each spec given
# (default: the tracking examples and the double integrator), two twins are written into
# $TWINS (default target/tracking-twins, rewritten only when they change): `<name>_trk` (terminal: tracking) and `<name>_inv`
# (terminal: invariant, the `tracking` block dropped, preview: false as tracking has it),
# both with simulation.steps cut to the steps before the invariant twin's first
# infeasible one (`mpc-gen simulate`). Then
#   criterion: the bench (bench/) with MPC_BENCH_SPECS=$TWINS and MPC_BENCH_EXAMPLES set
#              to the twins, their C and Rust medians from target/mpc-bench/table.md;
#   icount:    callgrind's instruction count per step of the generated Rust controller of
#              each twin along its own loop (driver in bench/tracking/driver.rs).
# Needs a built mpc-gen (cargo build --release -p mpc-codegen), rustc, valgrind (icount).
# Usage, from the repository's root:  sh bench/tracking.sh [all|criterion|icount] [SPEC...]
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
bin=${MPC_GEN:-$root/target/release/mpc-gen}
twins=${TWINS:-$root/target/tracking-twins}
what=${1:-all}
[ $# -gt 0 ] && shift
[ $# -eq 0 ] && set -- examples/tracking_jump.yaml examples/tracking_unreachable.yaml examples/double_integrator.yaml
mkdir -p "$twins"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# twin SPEC SUFFIX TERMINAL STEPS > twin.yaml
twin() {
    haspreview=0; grep -q '^  preview:' "$1" && haspreview=1
    awk -v suf="$2" -v term="$3" -v steps="$4" -v hp="$haspreview" '
        /^[^ #]/ { top = $1; skip = top == "tracking:" && term == "invariant" }
        skip { next }
        /^name:/ { print $0 "_" suf; next }
        top == "constraints:" && /^  terminal: *(tracking|invariant)/ { print "  terminal: " term; next }
        /^  steps:/ { if (steps != "") { print "  steps: " steps; next } }
        { print }
        /^trajectory:/ && term == "invariant" && !hp { print "  preview: false" }
    ' "$1"
}

names=""
for spec in "$@"; do
    name=$(sed -n 's/^name: *\([a-z0-9_]*\).*/\1/p' "$spec")
    twin "$spec" inv invariant "" >"$work/probe.yaml"
    "$bin" simulate "$work/probe.yaml" -o "$work/probe.csv" 2>/dev/null
    steps=$(awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "status") s = i; next }
                     $s < 0 { print NR - 2; found = 1; exit }
                     END { if (!found) print NR - 1 }' "$work/probe.csv")
    # Written only when changed, so that the bench's build script does not rerun.
    for v in trk:tracking inv:invariant; do
        twin "$spec" "${v%%:*}" "${v#*:}" "$steps" >"$work/twin.yaml"
        cmp -s "$work/twin.yaml" "$twins/${name}_${v%%:*}.yaml" 2>/dev/null ||
            cp "$work/twin.yaml" "$twins/${name}_${v%%:*}.yaml"
    done
    names="$names ${name}"
    echo "$name: both twins on the first $steps steps" >&2
done

if [ "$what" = all ] || [ "$what" = criterion ]; then
    list=$(for n in $names; do printf '%s_trk,%s_inv,' "$n" "$n"; done)
    (cd "$root" && MPC_BENCH_SPECS="$twins" MPC_BENCH_EXAMPLES="$list" \
        cargo bench -p mpc-bench -- --warm-up-time 1 --measurement-time 2 >&2)
    # The bench runs in bench/, where its default target folder is `target`.
    table=${CARGO_TARGET_DIR:-$root/bench/target}/mpc-bench/table.md
    printf '\ncriterion (µs per step, median; one run)\n\n| spec | nz / rows tracking | nz / rows invariant | C tracking | C invariant | C ratio | Rust tracking | Rust invariant | Rust ratio |\n|---|---|---|---|---|---|---|---|---|\n'
    for n in $names; do
        awk -F'|' -v n="$n" '
            function t(s) { gsub(/ /, "", s); return s }
            t($2) == n "_trk" { tz = t($3); tc = t($4); tr = t($6) }
            t($2) == n "_inv" { iz = t($3); ic = t($4); ir = t($6) }
            END { if (tc != "" && ic != "") printf "| %s | %s | %s | %s | %s | %.2f | %s | %s | %.2f |\n", n, tz, iz, tc, ic, tc / ic, tr, ir, tr / ir }
        ' "$table"
    done
fi

if [ "$what" = all ] || [ "$what" = icount ]; then
    count() { valgrind --tool=callgrind --callgrind-out-file=/dev/null "$@" 2>&1 | sed -n 's/.*Collected : //p'; }
    printf '\ncallgrind (instructions per step of the generated Rust controller)\n\n| spec | steps | tracking | invariant | ratio |\n|---|---|---|---|---|\n'
    for n in $names; do
        for v in trk inv; do
            spec="$twins/${n}_$v.yaml"
            "$bin" "$spec" -o "$work/gen_$v" --lang rust --force >/dev/null 2>&1
            mkdir -p "$work/$v"
            cp "$work/gen_$v/${n}_$v.rs" "$work/$v/ctl.rs"
            cp "$here/tracking/driver.rs" "$work/$v/driver.rs"
            "$bin" simulate "$spec" -o "$work/$v/loop.csv" 2>/dev/null
            awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i ~ /^x[0-9]+$/) c[++nx] = i
                               printf "pub const XS: &[[f64; %d]] = &[\n", nx; next }
                     { printf "    ["; for (j = 1; j <= nx; j++) printf "%s%s", $(c[j]) (index($(c[j]), ".") || index($(c[j]), "e") ? "" : ".0"), j < nx ? ", " : ""; print "]," }
                     END { print "];" }' "$work/$v/loop.csv" >"$work/$v/states.rs"
            rustc -O --edition 2021 "$work/$v/driver.rs" -o "$work/$v/driver" 2>/dev/null
            "$work/$v/driver" none >"$work/$v/passes" 2>"$work/$v/status"
        done
        zt=$(count "$work/trk/driver" none); at=$(count "$work/trk/driver" run)
        zi=$(count "$work/inv/driver" none); ai=$(count "$work/inv/driver" run)
        awk -v n="$n" -v s="$(cat "$work/trk/passes")" -v zt="$zt" -v at="$at" -v zi="$zi" -v ai="$ai" \
            -v st="$(cat "$work/trk/status")" -v si="$(cat "$work/inv/status")" 'BEGIN {
            gsub(/,/, "", zt); gsub(/,/, "", at); gsub(/,/, "", zi); gsub(/,/, "", ai)
            t = (at - zt) / s; i = (ai - zi) / s
            printf "| %s | %d (tracking: %s; invariant: %s) | %.0f | %.0f | %.3f |\n", n, s / 20, st, si, t, i, t / i }'
    done
fi
