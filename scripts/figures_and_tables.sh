#!/bin/bash
# The figures and tables of Figures 1-4 (does TEAC beat SAC?) and the tables of the first
# runs and of the divergence study's candidates, from the committed CSVs.
#   bash scripts/figures_and_tables.sh
# Figure 2's tau = 0.005 is Figure 1's teac runs of seeds 0-2 (teac-dual-adam, log-std
# >= -20), Figure 3's constant rule is Figure 2's tau = 0.1, and Figure 1's teac-floor (log-std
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

seed_dirs() {  # seed_dirs DIR FIRST LAST: DIR/seed=FIRST ... DIR/seed=LAST
  for k in $(seq "$2" "$3"); do echo "$1/seed=$k"; done
}

# the stable names of the configurations whose groups are read off config fields
# (results/README.md, "The configurations")
figure1_names=(--name "variant=teac, log_std_min=-5.0" teac-floor
  --name "variant=teac, log_std_min=-20.0" teac-dual-adam
  --name "variant=paper, log_std_min=-20.0" teac-paper
  --name "variant=published-code, log_std_min=-20.0" published-code
  --name "variant=sac, log_std_min=-20.0" sac-eq48)
floor_names=(--name log_std_min=-20.0 teac-dual-adam --name log_std_min=-5.0 teac-floor)
figure4_names=(--name "variant=sac, tau=0.005" sac-eq48 --name "variant=teac, tau=0.005" teac-floor
  --name "variant=teac, tau=0.5" teac-floor-tau0.5)
hopper_names=(--name teac teac-paper --name sac sac-eq48)
ppo_names=(--name variant=ppo ppo --name variant=ppo-sb3 ppo-sb3 --name variant=sb3-ppo sb3-ppo)

default_tau=$(with_runs $R/figure1_hopper/variant=teac/seed=0 $R/figure1_hopper/variant=teac/seed=1 \
  $R/figure1_hopper/variant=teac/seed=2)
constant=$(with_runs $R/figure2_tau/tau=0.1)
figure1=$(with_runs $R/figure1_hopper $R/probe_log_std_floor $R/figure1_walker_cheetah \
  $R/figure1_walker_cheetah_floor)
floor=$(with_runs $R/probe_log_std_floor)

# PPO is a row of Figure 1's Hopper-v5 table (its 1M-step runs of seeds 0-9, evaluated every
# 10k: 80k, 90k and 100k in the window), not a line of the figure, whose steps end at 100k
ppo_row=$(with_runs $R/ppo_hopper $R/ppo_hopper_seeds5_9)
if [ -n "$figure1" ]; then
  teac-np plot $figure1 --by variant log_std_min "${figure1_names[@]}" --out $R/figure1.png
  table $R/figure1.md teac-np summarize $figure1 $ppo_row --by variant log_std_min \
    "${figure1_names[@]}" ${ppo_row:+--name variant=ppo ppo} --versus sac-eq48
  table $R/figure1_binds.md teac-np binds $figure1 --by variant log_std_min "${figure1_names[@]}"
fi
if [ -n "$floor" ]; then  # the choice of the floor: teac-dual-adam against teac-floor
  table $R/default_floor.md teac-np summarize $R/figure1_hopper/variant=teac $floor \
    --by log_std_min "${floor_names[@]}" --versus teac-dual-adam
  table $R/default_floor_binds.md teac-np binds $R/figure1_hopper/variant=teac $floor \
    --by log_std_min "${floor_names[@]}"
fi
figure2() {  # figure2 SWEEP BINDS_NAME TAU_0.005_RUNS...: Figure 2 from SWEEP (results/SWEEP)
  local sweep=$1 binds_name=$2
  shift 2
  [ -n "$(with_runs $R/$sweep)" ] || return 0
  local versus=${1:+--versus tau=0.005}
  teac-np plot $R/$sweep "$@" --by tau --out $R/$sweep.png
  table $R/$sweep.md teac-np summarize $R/$sweep "$@" --by tau $versus
  table $R/$binds_name.md teac-np binds $R/$sweep "$@" --by tau --plot $R/$binds_name.png
}

figure3() {  # figure3 SWEEP CONSTANT_RUNS...: Figure 3 from SWEEP, the constant rule beside it
  local sweep=$1
  shift
  [ -n "$(with_runs $R/$sweep)" ] || return 0
  local versus=${1:+--versus eta_rule=constant}
  teac-np plot $R/$sweep "$@" --by eta_rule --out $R/$sweep.png
  table $R/$sweep.md teac-np summarize $R/$sweep "$@" --by eta_rule $versus
}

figure2 figure2_tau figure2_binds $default_tau
figure3 figure3_eta $constant
# Figures 2 and 3 again with teac-floor: tau = 0.005 is the probe's seeds 0-2, and the
# constant rule is figure2_tau_floor's tau = 0.1
figure2 figure2_tau_floor figure2_floor_binds $(with_runs $R/probe_log_std_floor/seed=0 \
  $R/probe_log_std_floor/seed=1 $R/probe_log_std_floor/seed=2)
figure3 figure3_eta_floor $(with_runs $R/figure2_tau_floor/tau=0.1)
# the paper's tuned tau for HalfCheetah-v5 (its Figure 4: tau = 0.5) beside Figure 1's teac-floor
# (tau = 0.005) and sac on the same seeds
tuned=$(with_runs $R/figure4_halfcheetah_tau)
if [ -n "$tuned" ]; then
  cheetah="$R/figure1_walker_cheetah/env=HalfCheetah-v5/variant=sac $R/figure1_walker_cheetah_floor/env=HalfCheetah-v5"
  teac-np plot $cheetah $tuned --by variant tau "${figure4_names[@]}" \
    --out $R/figure4_halfcheetah_tau.png
  table $R/figure4_halfcheetah_tau.md teac-np summarize $cheetah $tuned --by variant tau \
    "${figure4_names[@]}" --versus sac-eq48
  table $R/figure4_halfcheetah_binds.md teac-np binds $cheetah $tuned --by variant tau \
    "${figure4_names[@]}"
fi
# which SAC is the baseline: the screen (and its numerics split), each against sac-eq48
screen=$(with_runs $R/sac_screen_hopper $R/sac_screen_hopper_numerics)
if [ -n "$screen" ]; then
  teac-np plot $screen --by label --out $R/sac_screen_hopper.png
  table $R/sac_screen_hopper.md teac-np summarize $screen --by label --versus label=sac-eq48
fi
# PPO on Hopper-v5, 1M steps: ours, SB3's and ours with SB3's three choices (ppo-sb3) over
# seeds 0-9 each, against SB3's (when its runs are in) over 900k-1M
sb3_ppo=$(with_runs $R/ppo_hopper_sb3 $R/ppo_hopper_sb3_seeds5_9)
ppo=$(echo $ppo_row $sb3_ppo $(with_runs $R/ppo_hopper_sb3_choices $R/ppo_hopper_sb3_choices_seeds5_9))
if [ -n "$ppo" ]; then
  versus=$([ -n "$sb3_ppo" ] && echo "--versus sb3-ppo" || true)
  teac-np plot $ppo --by variant "${ppo_names[@]}" --out $R/ppo_hopper.png
  table $R/ppo_hopper.md teac-np summarize $ppo --by variant "${ppo_names[@]}" $versus \
    --window 900000 1000000 --marks 100000 1000000
fi
# our PPO in float32 against float64 on seeds 0-9: is precision what separates it from SB3's?
float32=$(with_runs $R/ppo_hopper_float32 $R/ppo_hopper_float32_seeds5_9)
if [ -n "$float32" ]; then
  table $R/ppo_hopper_float32.md teac-np summarize $ppo_row $float32 --by dtype \
    --name dtype=float64 ppo --name dtype=float32 ppo-float32 \
    --versus ppo --window 900000 1000000 --marks 100000 1000000
fi
# the SAC final: sac-sb3 against sac-sb3-schedule over ten seeds (the screen's seeds 0-4 and
# sac_final_hopper's 5-9, pooled: the two commits' updates are equal bit for bit), and
# Stable-Baselines3's own SAC (sb3-sac) over seeds 0-9; and the critic loss's 1/2 alone over
# ten seeds (the numerics split's 0-4 and the calibration's 5-9), a change Adam undoes but for
# its epsilon: the noise floor of a ten-seed comparison; and SAC at Tianshou's settings
# (sac-tianshou, seeds 0-4), the anchor's own, and on its step grid to 110,000 (sac-tianshou-110k,
# seeds 0-9, and with time-limit cuts stored as terminals, sac-tianshou-110k-cut-terminal);
# and the screen's second best, the tanh
# correction's 1e-6 alone (sac-sb3-schedule-eps), over ten seeds once its seeds 5-9 are in
final_runs=$(with_runs $R/sac_final_hopper $R/sac_sb3_hopper $R/sac_half_calibration_hopper \
  $R/sac_tianshou_hopper $R/sac_tianshou_grid_hopper $R/sac_tianshou_grid_cut_terminal_hopper)
eps=$(with_runs $R/sac_sb3_schedule_eps_hopper)
if [ -n "$final_runs" ]; then
  final=$(with_runs $R/sac_screen_hopper/label=sac-sb3 $R/sac_screen_hopper/label=sac-sb3-schedule \
    $R/sac_screen_hopper_numerics/label=sac-sb3-schedule-half $final_runs \
    ${eps:+$R/sac_screen_hopper_numerics/label=sac-sb3-schedule-eps $eps})
  teac-np plot $final --by label --out $R/sac_final_hopper.png
  table $R/sac_final_hopper.md teac-np summarize $final --by label --versus label=sac-sb3
fi
# TEAC's update on sac-sb3's base (the paper's tau = 0.005, and the tau screen's 0.01 and
# 0.05, with 0.01's seeds 5-9 from teac_sb3_base_tau001_hopper; the three with alpha starting
# at 0) and sac-sb3 with TEAC's log-std floor, against sac-sb3's ten seeds; how often the
# bound binds, and alpha
teac_runs=$(with_runs $R/teac_sb3_base_hopper $R/teac_sb3_base_tau_hopper \
  $R/teac_sb3_base_tau001_hopper $R/teac_sb3_base_alpha0_hopper $R/sac_sb3_floor_hopper)
sac_sb3=$(with_runs $R/sac_screen_hopper/label=sac-sb3 $R/sac_final_hopper/label=sac-sb3)
if [ -n "$teac_runs" ]; then
  teac_base="$sac_sb3 $teac_runs"
  teac-np plot $teac_base --by label --out $R/teac_sb3_base_hopper.png
  table $R/teac_sb3_base_hopper.md teac-np summarize $teac_base --by label \
    --versus label=sac-sb3
  table $R/teac_sb3_base_binds.md teac-np binds $teac_base --by label
fi
# sac-sb3, teac-floor-sb3 and its tau = 0.01 over seeds 10-19 alone, on which no
# configuration was chosen, and over seeds 0-19 pooled (the question of the README), with the
# paper's tuned tau = 0.1 for Hopper over seeds 0-19 beside them; how often each bound binds
fresh=$(with_runs $R/teac_sac_hopper_seeds10_19)
# seeds 5-9 of teac-floor-sb3 and 5-19 of its tau = 0.1, among the seeds no choice was made on
teac_5_9=$(seed_dirs $R/teac_sb3_base_hopper/label=teac-floor-sb3 5 9)
tau01_5_19=$(seed_dirs $R/teac_sb3_base_tau01_hopper/label=teac-floor-sb3-tau0.1 5 19)
if [ -n "$fresh" ]; then
  table $R/teac_sac_hopper_seeds10_19.md teac-np summarize $fresh --by label \
    --versus label=sac-sb3
  pooled="$sac_sb3 $(with_runs $R/teac_sb3_base_hopper/label=teac-floor-sb3 \
    $R/teac_sb3_base_tau_hopper/label=teac-floor-sb3-tau0.01 $R/teac_sb3_base_tau001_hopper) $fresh \
    $(with_runs $R/teac_sb3_base_tau01_hopper)"
  teac-np plot $pooled --by label --out $R/teac_sac_hopper_seeds0_19.png
  table $R/teac_sac_hopper_seeds0_19.md teac-np summarize $pooled --by label \
    --versus label=sac-sb3
  table $R/teac_sac_hopper_seeds0_19_binds.md teac-np binds $pooled --by label
  # seeds 5-19, the fifteen on which no choice was made (the SAC and tau screens chose on
  # seeds 0-4): sac-sb3, teac-floor-sb3, its tau = 0.01 and the paper's tau = 0.1
  unselected="$(with_runs $R/sac_final_hopper/label=sac-sb3 $teac_5_9 \
    $R/teac_sb3_base_tau001_hopper) $fresh $(with_runs $tau01_5_19)"
  table $R/teac_sac_hopper_seeds5_19.md teac-np summarize $unselected --by label \
    --versus label=sac-sb3
fi
# seeds 20-29 of sac-sb3, teac-floor-sb3 and its tau = 0.1 alone, and with seeds 5-19 as the
# twenty-five seeds on which no choice was made: each against sac-sb3, and the two bounds
# against each other (they differ in tau alone: is the binding bound what holds TEAC below?)
later=$(with_runs $R/teac_sac_hopper_seeds20_29)
if [ -n "$later" ]; then
  table $R/teac_sac_hopper_seeds20_29.md teac-np summarize $later --by label \
    --versus label=sac-sb3
  bounds25="$(with_runs $teac_5_9 $R/teac_sac_hopper_seeds10_19/label=teac-floor-sb3 \
    $tau01_5_19 $later/label=teac-floor-sb3 $later/label=teac-floor-sb3-tau0.1)"
  unselected25="$(with_runs $R/sac_final_hopper/label=sac-sb3 \
    $R/teac_sac_hopper_seeds10_19/label=sac-sb3 $later/label=sac-sb3) $bounds25"
  teac-np plot $unselected25 --by label --out $R/teac_sac_hopper_seeds5_29.png
  table $R/teac_sac_hopper_seeds5_29.md teac-np summarize $unselected25 --by label \
    --versus label=sac-sb3
  table $R/teac_tau_hopper_seeds5_29.md teac-np summarize $bounds25 --by label \
    --versus label=teac-floor-sb3
  table $R/teac_sac_hopper_seeds5_29_binds.md teac-np binds $unselected25 --by label
fi
# the two presets' configurations on Walker2d-v5 and HalfCheetah-v5, seeds 0-9: TEAC's
# default against SAC on their shared base, each task against its own sac-sb3; and the
# README's figure, the two presets on the three tasks (Hopper-v5 over seeds 0-19)
presets=$(with_runs $R/presets_walker_cheetah $R/presets_walker_cheetah_seeds5_9)
if [ -n "$presets" ]; then
  teac-np plot $presets --by label --out $R/presets_walker_cheetah.png
  table $R/presets_walker_cheetah.md teac-np summarize $presets --by label --versus label=sac-sb3
  table $R/presets_walker_cheetah_binds.md teac-np binds $presets --by label
  hopper_presets="$sac_sb3 $(with_runs $R/teac_sb3_base_hopper/label=teac-floor-sb3 \
    $R/teac_sac_hopper_seeds10_19/label=sac-sb3 $R/teac_sac_hopper_seeds10_19/label=teac-floor-sb3)"
  teac-np plot $hopper_presets $presets --by label --name label=sac-sb3 sac-sb3 \
    --name label=teac-floor-sb3 teac-floor-sb3 --out $R/presets_three_tasks.png
fi
# the two presets on Walker2d-v4, whose model (the right foot's friction) is v3's, beside
# their Walker2d-v5 runs: is the task's version the gap to Tianshou's SAC on Walker2d?
walker_v4=$(with_runs $R/sac_sb3_walker2d_v4 $R/teac_walker2d_v4 $R/presets_walker2d_v4_seeds5_9)
if [ -n "$walker_v4" ]; then
  walker="$walker_v4 $(with_runs $R/presets_walker_cheetah/env=Walker2d-v5 \
    $R/presets_walker_cheetah_seeds5_9/env=Walker2d-v5)"
  teac-np plot $walker --by label --out $R/walker2d_versions.png
  table $R/walker2d_versions.md teac-np summarize $walker --by label --versus label=sac-sb3
fi
# results/hopper's and the divergence study's tables, printed by the same summarize as
# the others, so that every table has the same columns
table $R/summary.md teac-np summarize $R/hopper "${hopper_names[@]}"
teac-np plot $R/hopper/*_seed* "${hopper_names[@]}" --out $R/hopper_returns.png
table $R/divergence_candidates.md teac-np summarize $R/divergence_candidates/sweep --by label
python scripts/refresh_tables.py
