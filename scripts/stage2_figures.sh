#!/bin/bash
# The figures and tables of stage 2 (issue: does TEAC beat SAC?), from the committed CSVs.
#   bash scripts/stage2_figures.sh
# Figure 2's tau = 0.005 is Figure 1's teac runs of seeds 0-2 (stage 1's default, log-std
# >= -20), Figure 3's constant rule is Figure 2's tau = 0.1, and Figure 1's default (log-std
# >= -5) is the floor probe on Hopper and figure1_walker_cheetah_floor elsewhere; each part is
# drawn from the runs committed so far, and a table is replaced only when its command succeeds.
set -euo pipefail
cd "$(dirname "$0")/.."
R=results

table() {  # table OUT.md COMMAND...: write COMMAND's output to OUT.md if it succeeds
  local out=$1
  shift
  "$@" > "$out.tmp" && mv "$out.tmp" "$out"
}

with_runs() {  # the arguments that hold at least one run (a progress.csv in or below them)
  for dir in "$@"; do
    [ -n "$(find "$dir" -name progress.csv -print -quit 2>/dev/null)" ] && echo "$dir"
  done
  return 0
}

default_tau=$(with_runs $R/figure1_hopper/variant=teac/seed=0 $R/figure1_hopper/variant=teac/seed=1 \
  $R/figure1_hopper/variant=teac/seed=2)
constant=$(with_runs $R/figure2_tau/tau=0.1)
figure1=$(with_runs $R/figure1_hopper $R/probe_log_std_floor $R/figure1_walker_cheetah \
  $R/figure1_walker_cheetah_floor)
floor=$(with_runs $R/probe_log_std_floor)

if [ -n "$figure1" ]; then
  teac-np plot $figure1 --by variant log_std_min --out $R/figure1.png
  table $R/figure1.md teac-np summarize $figure1 --by variant log_std_min \
    --versus "variant=sac, log_std_min=-20.0"
  table $R/figure1_binds.md teac-np binds $figure1 --by variant log_std_min
fi
if [ -n "$floor" ]; then  # the default chosen again: stage 1's default against the floor
  table $R/default_floor.md teac-np summarize $R/figure1_hopper/variant=teac $floor \
    --by log_std_min --versus log_std_min=-20.0
  table $R/default_floor_binds.md teac-np binds $R/figure1_hopper/variant=teac $floor \
    --by log_std_min
fi
if [ -n "$(with_runs $R/figure2_tau)" ]; then
  versus=${default_tau:+--versus tau=0.005}
  teac-np plot $R/figure2_tau $default_tau --by tau --out $R/figure2_tau.png
  table $R/figure2_tau.md teac-np summarize $R/figure2_tau $default_tau --by tau $versus
  table $R/figure2_binds.md teac-np binds $R/figure2_tau $default_tau --by tau \
    --plot $R/figure2_binds.png
fi
if [ -n "$(with_runs $R/figure3_eta)" ]; then
  versus=${constant:+--versus eta_rule=constant}
  teac-np plot $R/figure3_eta $constant --by eta_rule --out $R/figure3_eta.png
  table $R/figure3_eta.md teac-np summarize $R/figure3_eta $constant --by eta_rule $versus
fi
# Figures 2 and 3 again with the floor default: tau = 0.005 is the probe's seeds 0-2, and the
# constant rule is figure2_tau_floor's tau = 0.1
floor_tau=$(with_runs $R/probe_log_std_floor/seed=0 $R/probe_log_std_floor/seed=1 \
  $R/probe_log_std_floor/seed=2)
floor_constant=$(with_runs $R/figure2_tau_floor/tau=0.1)
if [ -n "$(with_runs $R/figure2_tau_floor)" ]; then
  versus=${floor_tau:+--versus tau=0.005}
  teac-np plot $R/figure2_tau_floor $floor_tau --by tau --out $R/figure2_tau_floor.png
  table $R/figure2_tau_floor.md teac-np summarize $R/figure2_tau_floor $floor_tau --by tau $versus
  table $R/figure2_floor_binds.md teac-np binds $R/figure2_tau_floor $floor_tau --by tau \
    --plot $R/figure2_floor_binds.png
fi
if [ -n "$(with_runs $R/figure3_eta_floor)" ]; then
  versus=${floor_constant:+--versus eta_rule=constant}
  teac-np plot $R/figure3_eta_floor $floor_constant --by eta_rule --out $R/figure3_eta_floor.png
  table $R/figure3_eta_floor.md teac-np summarize $R/figure3_eta_floor $floor_constant \
    --by eta_rule $versus
fi
# the earlier results' tables, printed again so that every table has today's columns
table $R/summary.md teac-np summarize $R/hopper
table $R/stage1.md teac-np summarize $R/stage1/sweep --by label
python scripts/refresh_tables.py
