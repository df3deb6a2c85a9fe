#!/bin/bash
# navlab-slurm-script: written by `navlab slurm`, which may replace this file (and no file without this line).
#
# Experiment "small" (/data/my exps/small.toml): 4 trial(s) as a SLURM job array of 4 task(s)
# into /data/my runs/small. Task K runs shard K/4 of the trial list (trial i, in trials.csv
# order, is in shard i % 4 + 1) with `navlab run --shard K/4 --resume`.
#   bash '/data/my runs/small.slurm.sh'
#       submits the array, and a check job that runs `navlab status` and `navlab report`
#       when every task has ended (navlab slurm --submit runs this)
#   sbatch '/data/my runs/small.slurm.sh'
#       submits the array only
#   sbatch --array=3,7 '/data/my runs/small.slurm.sh'
#       runs tasks 3 and 7 again (their finished trials are skipped)
# 120 s before a task's time limit SLURM sends its shell USR1, which navlab gets as
# TERM: navlab saves its state and exits 75, and the task requeues itself to resume.
# On scancel, preemption or scontrol requeue every process gets TERM: navlab saves,
# and a task that SLURM requeues resumes.
# Logs: /data/my runs/small/.navlab/slurm/<array job>_<task>.log. See docs/cluster.md.
#SBATCH --job-name=navlab-small
#SBATCH --array=1-4%2
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=2
#SBATCH --time=12:00:00
#SBATCH --mem=4G
#SBATCH --partition=long
#SBATCH --account=lab
#SBATCH --requeue
#SBATCH --signal=B:USR1@120
#SBATCH --open-mode=append
#SBATCH --output="/data/my runs/small/.navlab/slurm/%A_%a.log"

# What the tasks run, from the `navlab slurm` command line.
navlab=/opt/navlab/bin/navlab
plugin_path=(--plugin-path '/opt/my plugins')
file='/data/my exps/small.toml'
out='/data/my runs/small'
sets=(--set env.platform_radius=1.0 --set 'experiment.description=it'\''s "quoted"')
name=small
trials=4
shards=4
script='/data/my runs/small.slurm.sh'
logs="$out/.navlab/slurm"

# Two ways a task is stopped. Before its time limit SLURM sends USR1 to this
# shell only (--signal=B:USR1@...): the shell passes it on to navlab as TERM,
# navlab saves its state and exits 75, and the task requeues itself. Otherwise
# SLURM sends TERM to every process of the task (scancel, preemption,
# scontrol requeue, the time limit itself): navlab has it too, saves its state
# and exits 75, and SLURM decides whether the task runs again; the shell only
# stays until navlab has exited. bash runs no trap while a foreground child
# runs, so navlab runs in the background; the shell polls it rather than
# `wait`ing, as a wait that a trap interrupts can lose the exit code of a
# child that exits meanwhile.
run_task() {
  if [ ! -x "$navlab" ]; then
    echo "navlab slurm: $navlab is missing on $(hostname); the nodes need" \
         "this navlab build, at this path (a shared file system)" >&2
    exit 2
  fi
  local task=$SLURM_ARRAY_TASK_ID
  if [ "$task" -lt 1 ] || [ "$task" -gt "$shards" ]; then
    echo "navlab slurm: array task $task is not one of 1-$shards" >&2
    exit 2
  fi
  # this shard's trials, and the task's cores shared out among them
  local cpus=${SLURM_CPUS_PER_TASK:-1}
  local mine=$(( (trials - task) / shards + 1 ))
  local jobs=$(( cpus < mine ? cpus : mine ))
  echo "navlab slurm: task $task of $shards (job ${SLURM_ARRAY_JOB_ID}_$task," \
       "start $(( ${SLURM_RESTART_COUNT:-0} + 1 ))) on $(hostname)," \
       "$(date '+%F %T'): $mine trial(s) on $cpus core(s)"
  "$navlab" "${plugin_path[@]}" run "$file" --out "$out" \
    --shard "$task/$shards" --resume --jobs "$jobs" \
    --threads "$(( cpus / jobs ))" "${sets[@]}" &
  child=$!
  warned=
  trap 'warned=1; kill -TERM "$child" 2>/dev/null' USR1
  trap ':' TERM INT
  while kill -0 "$child" 2>/dev/null; do sleep 1; done
  wait "$child"
  local rc=$?
  trap - USR1 TERM INT
  case $rc in
    0)
      echo "navlab slurm: task $task done, $(date '+%F %T')" ;;
    75)
      echo "navlab slurm: navlab saved its state and stopped (exit 75)," \
           "$(date '+%F %T')"
      if [ -n "$warned" ]; then
        # the time limit is near: back into the queue, to resume (a
        # requeued task keeps its array index and its log)
        echo "navlab slurm: requeueing ${SLURM_ARRAY_JOB_ID}_$task"
        scontrol requeue "${SLURM_ARRAY_JOB_ID}_$task" ||
          echo "navlab slurm: the requeue failed; rerun the task:" \
               "sbatch --array=$task '$script'" >&2
      else
        echo "navlab slurm: SLURM stopped the task; if it does not requeue" \
             "it, rerun it (it resumes): sbatch --array=$task '$script'"
      fi ;;
    *)
      echo "navlab slurm: navlab run failed (exit $rc); once the cause is" \
           "fixed, rerun the task (its finished trials are kept):" \
           "sbatch --array=$task '$script'" >&2 ;;
  esac
  exit "$rc"
}

# The array, then a job that checks the run folder once every task has ended
# (afterany: also after failed tasks, which it reports).
submit() {
  if ! command -v sbatch >/dev/null; then
    echo "navlab slurm: sbatch not found; submit from a machine of the" \
         "SLURM cluster" >&2
    exit 127
  fi
  mkdir -p "$logs" || exit 1
  local array check
  array=$(sbatch --parsable "$0") || exit 1
  array=${array%%;*}
  echo "submitted the job array $array ($shards task(s)): squeue -j $array"
  check=$(sbatch --parsable --array=0 --dependency="afterany:$array" \
            --job-name="navlab-$name-check" --cpus-per-task=1 --time=30 \
            --no-requeue --output="${logs//%/%%}/check_%A.log" "$0" check) || {
    echo "navlab slurm: the check job was not submitted; once the array" \
         "has ended: $navlab status $out" >&2
    exit 1
  }
  check=${check%%;*}
  echo "submitted the check job $check (navlab status, then navlab report," \
       "once the array has ended): $logs/check_$check.log"
}

case "${1:-}" in
  submit) submit ;;
  check)
    # the report, once every trial is complete; a report that fails is
    # reported and leaves the check COMPLETED
    "$navlab" "${plugin_path[@]}" status "$out" || exit
    "$navlab" "${plugin_path[@]}" report "$out" ||
      echo "navlab slurm: the report was not made; once the cause is fixed:" \
           "$navlab report $out" >&2 ;;
  "")
    if [ -n "${SLURM_ARRAY_TASK_ID:-}" ]; then run_task; else submit; fi ;;
  *)
    echo "usage: bash $0 [submit] (sbatch runs it as the array's tasks)" >&2
    exit 2 ;;
esac
