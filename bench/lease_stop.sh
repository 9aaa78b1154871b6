#!/usr/bin/env bash
# Stop the running bench/lease_job.sh and everything it started, by its process group (setsid made
# the job a group's leader and it wrote its id to JOB_PID, default /tmp/job.pid): SIGTERM first, so
# that a `catwarp train` saves its checkpoint, SIGKILL after STOP_WAIT seconds (default 30) for what
# is left. The phases' outputs stay in /tmp/gout; the caches are not packed (the job did not end).
# Never stop a job with `pkill -f PATTERN` from a `run` call: the pattern is in the call's own
# command line too, so it kills the call's shell, and on 2026-12-25 that lost the machine
# (bench/results/h100_20261225_0549). Then start the next job as usual; lease_poll.sh reads the
# steps of the latest start.
pidfile=${JOB_PID:-/tmp/job.pid}
[ -f "$pidfile" ] || { echo "lease_stop: no $pidfile (no job started under setsid)"; exit 1; }
pgid=$(cat "$pidfile")
case "$pgid" in '' | *[!0-9]*) echo "lease_stop: $pidfile holds no process group id"; exit 1 ;; esac
if ! kill -0 -- "-$pgid" 2> /dev/null; then
  echo "lease_stop: job $pgid had already ended"
  rm -f "$pidfile"
  exit 0
fi
kill -TERM -- "-$pgid"
for _ in $(seq "${STOP_WAIT:-30}"); do
  kill -0 -- "-$pgid" 2> /dev/null || break
  sleep 1
done
kill -0 -- "-$pgid" 2> /dev/null && kill -KILL -- "-$pgid"
echo "== $(date +%T) stopped: lease_stop.sh" >> "${GOUT:-/tmp/gout}/steps.txt"
rm -f "$pidfile"
echo "lease_stop: job $pgid stopped"
