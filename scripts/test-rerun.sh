#!/usr/bin/env bash
# Tests the visual log (feature `rerun`, issue 15) end to end: builds
# pepper-agent and pepper-train with the feature (dev profile, resolved as the
# README's test command resolves, so its dependencies are reused), makes a small simulated dataset and a model with the
# release programs CI builds anyway, runs `pepper-agent offline --rerun` with
# the paper's rule and with the learned policy and `pepper-train evaluate
# --rerun`, `offline --rerun-connect` to a live server (`rerun --save`),
# `run --rerun` and `record --rerun` against the emulated arm over a
# pty, and reads each recording back with the Python rerun-sdk of the
# crate's version (scripts/check_rerun_recording.py: entity paths and counts
# per pepper against the JSON the same runs print). Prints build and run
# times and the recordings' sizes.
#   scripts/test-rerun.sh            (KEEP=DIR keeps the recordings in DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
target="${CARGO_TARGET_DIR:-$root/target}"
t0=$(date +%s)
say() { echo "test-rerun: $* ($(($(date +%s) - t0)) s)"; }

# The Python SDK must be the crate's version (the .rrd format follows it).
version=$(awk '/^name = "rerun"$/ { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)
[ -n "$version" ] || { echo "test-rerun: no rerun crate in Cargo.lock" >&2; exit 1; }

work=$(mktemp -d)
server=
# A failed step must not leave the live server of the --rerun-connect check running.
trap '[ -z "$server" ] || kill -KILL -- "-$server" 2>/dev/null; rm -rf "$work"' EXIT
python3 -m venv "$work/venv"
py="$work/venv/bin/python"
timeout 600 "$py" -m pip install -q --disable-pip-version-check "rerun-sdk==$version"
say "rerun-sdk $version installed"

# Release programs for the data (the same set test-controller-py.sh builds).
cargo build -q --release -p pepper-agent -p pepper-sim-cli -p model-export -p pepper-bench-tests --bins
b=$(date +%s)
# One build of both programs with the feature, resolved as `cargo test
# --workspace` resolves (the whole workspace, dev-dependencies on: `--test
# cli` picks the two crates' CLI tests, whose build makes their programs), so
# that every dependency (rerun's ~470 crates among them: pepper-visual is a
# workspace member, built by the README's test command) is the artifact that
# command already built; only pepper-agent and model-export are compiled
# again. `cargo build -p pepper-agent --features rerun` would resolve tokio
# and others without the dev-dependencies' features and rebuild everything
# above them. The log's own unit tests run in `cargo test --workspace`.
cargo test -q --workspace --features pepper-agent/rerun,model-export/rerun --no-run --test cli
say "built with --features rerun in $(($(date +%s) - b)) s"
mkdir "$work/bin"
cp "$target/debug/pepper-agent" "$work/bin/pepper-agent-rerun"
cp "$target/debug/pepper-train" "$work/bin/pepper-train-rerun"
for p in pepper-train pepper-sim bench-dataset; do cp "$target/release/$p" "$work/bin/"; done
bin="$work/bin"

# 20 simulated red peppers (10 immature, 10 mature); cheap robot time so
# that eq. 1 asks for extra views.
"$bin/bench-dataset" sim "$work/dataset" 7 10
sed -e 's/^c_robot = .*/c_robot = 1.0e-6/' boards/sim.toml > "$work/learned.toml"
sed -e 's/^\[link\]/[decision]\npolicy = "paper"\n\n[link]/' "$work/learned.toml" > "$work/paper.toml"
grep -q '^policy = "paper"' "$work/paper.toml"
"$bin/pepper-train" train --dataset "$work/dataset" --variety red --trees 50 \
  --board "$work/learned.toml" --out "$work/model.pcm" > /dev/null
say "dataset and model made"

# An existing recording of the same name is replaced by the finished log
# (a file of another kind would be refused without --force: docs/dataset-format.md,
# "Outputs and inputs"; this one starts as a Rerun recording does, "RRF" and
# a version digit).
printf 'RRF2 an older recording' > "$work/paper.rrd"
for rule in paper learned; do
  s=$(date +%s)
  timeout 300 "$bin/pepper-agent-rerun" offline --board "$work/$rule.toml" --model "$work/model.pcm" \
    --dataset "$work/dataset" --peppers 8 --rerun "$work/$rule.rrd" > "$work/$rule.jsonl"
  e=$(($(date +%s) - s))
  grep -q "\"policy\":\"$rule\"" "$work/$rule.jsonl"
  timeout 300 "$py" -B scripts/check_rerun_recording.py agent "$work/$rule.rrd" "$work/$rule.jsonl"
  say "offline --rerun ($rule rule): 8 peppers in $e s, $(du -k "$work/$rule.rrd" | cut -f1) KiB"
done

# --rerun-connect: stream to a live Rerun server (the SDK's `rerun --save`,
# which writes what arrives over gRPC to a file), then check what it got.
port=$("$py" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
# Its own session, so that one signal reaches the Python launcher and the
# viewer binary it starts.
setsid "$work/venv/bin/rerun" --port "$port" --save "$work/live.rrd" > "$work/live-server.log" 2>&1 &
server=$!
for _ in $(seq 100); do (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null && break; sleep 0.1; done
timeout 300 "$bin/pepper-agent-rerun" offline --board "$work/paper.toml" --model "$work/model.pcm" \
  --dataset "$work/dataset" --peppers 4 --rerun-connect "127.0.0.1:$port" > "$work/live.jsonl"
sleep 2
kill -INT -- "-$server" 2>/dev/null || true
for _ in $(seq 50); do kill -0 "$server" 2>/dev/null || break; sleep 0.1; done
kill -KILL -- "-$server" 2>/dev/null || true
wait "$server" 2>/dev/null || true
server=
timeout 300 "$py" -B scripts/check_rerun_recording.py agent "$work/live.rrd" "$work/live.jsonl"
say "offline --rerun-connect to a live server: $(du -k "$work/live.rrd" | cut -f1) KiB received"

# run and record against the emulated arm over a pty (the simulated board).
for cmd in run record; do
  mkdir -p "$work/$cmd/spool"
  timeout 120 "$bin/pepper-sim" arm --port "$work/$cmd/tty" --create-pty --dataset "$work/dataset" \
    --spool "$work/$cmd/spool" --board "$work/learned.toml" --time-scale 0.01 > "$work/$cmd/arm.log" 2>&1 &
  arm=$!
  for _ in $(seq 50); do [ -e "$work/$cmd/tty" ] && break; sleep 0.1; done
  s=$(date +%s)
  if [ "$cmd" = run ]; then
    # Serves until stopped: TERM once the 20 peppers are answered.
    "$bin/pepper-agent-rerun" run --board "$work/learned.toml" --model "$work/model.pcm" \
      --port "$work/run/tty" --spool "$work/run/spool" --log "$work/run/decisions.jsonl" --arm-time-scale 0.01 \
      --rerun "$work/run.rrd" 2> "$work/run/agent.log" &
    agent=$!
    for _ in $(seq 900); do
      [ -f "$work/run/decisions.jsonl" ] && [ "$(wc -l < "$work/run/decisions.jsonl")" -ge 20 ] && break
      sleep 0.2
    done
    kill -TERM "$agent"
    wait "$agent"
    timeout 300 "$py" -B scripts/check_rerun_recording.py run "$work/run.rrd" "$work/run/decisions.jsonl"
  else
    head -5 "$work/dataset/labels.csv" > "$work/record/labels.csv"
    timeout 300 "$bin/pepper-agent-rerun" record --board "$work/learned.toml" --out "$work/record/out" \
      --labels "$work/record/labels.csv" --port "$work/record/tty" --spool "$work/record/spool" \
      --rerun "$work/record.rrd" 2> "$work/record/agent.log"
    timeout 300 "$py" -B scripts/check_rerun_recording.py record "$work/record.rrd" 4
  fi
  kill "$arm" 2>/dev/null || true
  wait "$arm" 2>/dev/null || true
  say "$cmd --rerun: $(($(date +%s) - s)) s, $(du -k "$work/$cmd.rrd" | cut -f1) KiB"
done

s=$(date +%s)
timeout 900 "$bin/pepper-train-rerun" evaluate --dataset "$work/dataset" --variety red --trees 20 \
  --board "$work/learned.toml" --json "$work/eval.json" --rerun "$work/eval.rrd" > /dev/null
e=$(($(date +%s) - s))
read -r n methods < <("$py" -c '
import json, sys
v = json.load(open(sys.argv[1]))["varieties"][0]
print(v["n_test_peppers"], ",".join(m["method"] for m in v["methods"]))' "$work/eval.json")
timeout 300 "$py" -B scripts/check_rerun_recording.py evaluate "$work/eval.rrd" "$n" "$methods"
say "evaluate --rerun: $n test peppers in $e s, $(du -k "$work/eval.rrd" | cut -f1) KiB"
# Each log was written as .NAME.tmp-PID and renamed at its end: none is left.
left=$(find "$work" -maxdepth 1 -name '.*.tmp-*')
if [ -n "$left" ]; then
  echo "test-rerun: temporary files left: $left" >&2
  exit 1
fi

if [ -n "${KEEP:-}" ]; then
  mkdir -p "$KEEP"
  cp "$work"/*.rrd "$work"/*.jsonl "$KEEP/"
  say "recordings kept in $KEEP"
fi
say "passed"
