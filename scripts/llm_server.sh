#!/usr/bin/env bash
# A real OpenAI-compatible LLM server on this machine, offline: `transformers serve` with the local model.
#
#   scripts/llm_server.sh start [--model GGUF-OR-DIR] [--host 127.0.0.1] [--port 8000] [--dir DIR] [--wait S]
#   scripts/llm_server.sh stop [--dir DIR]
#   scripts/llm_server.sh status [--dir DIR]
#
# start: serves the model (default: the embedded SmolLM2, converted once into its safetensors cache by
# `python -m llm_nar_ros.llm.local_model`) in the background, in its own process group, on CPU in float32,
# with no model hub (HF_HUB_OFFLINE=1); waits (up to --wait, default 600 s) until /health answers, then prints
#   base_url http://HOST:PORT/v1
#   model /path/of/the/model/directory
# which are what `llm-nar solve --backend http --base-url ... --model ...` and llm_prompter's base_url and
# model take (the server needs no key: leave OPENAI_API_KEY unset or any value). The server's PID and log
# go to DIR (default out/llm_server). stop: SIGINT to the group, then SIGTERM, then SIGKILL.
# Exit status: 0 done; 1 the server did not come up (the log's tail is printed) or is not running (status);
# 2 usage, a server already running from DIR, or a python3 or `transformers` on PATH that lacks what it needs.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cmd="${1:-}"; [ $# -gt 0 ] && shift
model=""; host="127.0.0.1"; port=8000; dir="$root/out/llm_server"; wait_s=600
usage() { sed -n '3,6p' "$0" | sed 's/^# \{0,3\}//' >&2; exit 2; }
while [ $# -gt 0 ]; do
  case "$1" in
    --model) model="$2"; shift 2 ;;
    --host) host="$2"; shift 2 ;;
    --port) port="$2"; shift 2 ;;
    --dir) dir="$2"; shift 2 ;;
    --wait) wait_s="$2"; shift 2 ;;
    *) echo "llm_server.sh: unknown option '$1'" >&2; usage ;;
  esac
done
case "$port" in ''|*[!0-9]*) echo "llm_server.sh: --port must be a number, not '$port'" >&2; exit 2 ;; esac
# The python3 and `transformers` on PATH: the venv's after `source scripts/env.sh`, or a ROS 2 Jazzy install's
# with the package's requirements (README, "With an existing ROS 2 Jazzy install").
py=python3
serve=transformers
pid_file="$dir/pid"
running() { [ -f "$pid_file" ] && kill -0 "$(cat "$pid_file")" 2>/dev/null; }

case "$cmd" in
  start)
    if running; then echo "llm_server.sh: a server from $dir already runs (PID $(cat "$pid_file"))" >&2; exit 2; fi
    command -v "$py" >/dev/null || { echo "llm_server.sh: no python3 on PATH (source scripts/env.sh)" >&2; exit 2; }
    if ! why="$(PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" "$py" -c 'import httpx, torch, transformers, llm_nar_ros.llm.local_model' 2>&1)"; then
      echo "llm_server.sh: python3 on PATH ($(command -v "$py")) cannot load the model:" \
           "$(printf '%s' "$why" | tail -n 1) (source scripts/env.sh, or install the package's requirements)" >&2
      exit 2
    fi
    command -v "$serve" >/dev/null || { echo "llm_server.sh: no \`transformers\` command on PATH (its" \
      "\`transformers serve\` runs the server: source scripts/env.sh, or pip install the transformers of" \
      "requirements.txt)" >&2; exit 2; }
    mkdir -p "$dir"
    model_dir="$(PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}" "$py" -m llm_nar_ros.llm.local_model ${model:+"$model"})"
    HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 setsid "$serve" serve "$model_dir" --host "$host" --port "$port" \
      --device cpu --dtype float32 --log-level warning > "$dir/server.log" 2>&1 < /dev/null &
    echo $! > "$pid_file"
    echo "$host:$port" > "$dir/address"
    deadline=$(( $(date +%s) + ${wait_s%.*} ))
    until "$py" -c 'import sys, httpx; sys.exit(httpx.get(sys.argv[1], timeout=2).status_code != 200)' \
          "http://$host:$port/health" 2>/dev/null; do
      if ! running || [ "$(date +%s)" -ge "$deadline" ]; then
        echo "llm_server.sh: the server did not come up on $host:$port; its log ($dir/server.log) ends:" >&2
        tail -n 20 "$dir/server.log" >&2 || true
        "$0" stop --dir "$dir" >/dev/null 2>&1 || true
        exit 1
      fi
      sleep 0.5
    done
    echo "base_url http://$host:$port/v1"
    echo "model $model_dir"
    ;;
  stop)
    running || { rm -f "$pid_file"; echo "llm_server.sh: no server running from $dir"; exit 0; }
    pgid="$(cat "$pid_file")"
    for sig in INT TERM KILL; do
      kill "-$sig" -- "-$pgid" 2>/dev/null || true
      for _ in $(seq 50); do kill -0 "$pgid" 2>/dev/null || break 2; sleep 0.1; done
    done
    rm -f "$pid_file"
    echo "llm_server.sh: stopped"
    ;;
  status)
    if running; then echo "running (PID $(cat "$pid_file")) on $(cat "$dir/address" 2>/dev/null)"; else echo "not running"; exit 1; fi
    ;;
  *) usage ;;
esac
