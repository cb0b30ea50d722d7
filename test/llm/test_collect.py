"""collect-llm over a real loopback HTTP server: teacher-forced and own-rollout shards, resumable."""

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from llm_nar_ros.core.errors import ConfigError
from llm_nar_ros.llm.backends.base import BackendError
from llm_nar_ros.llm.backends.http import HttpBackend
from llm_nar_ros.llm.collect import collect


def test_collect_writes_shards_with_labels_and_transcripts(tmp_path, chat_server):
    for _ in range(400):
        chat_server.push_completion("Agent 1: up\nAgent 2: left")
    backend = HttpBackend(chat_server.url, "m", timeout_s=60)
    cells = [(5, 0.0, 2)]
    m = collect(tmp_path, backend, cells, 2, episodes_per_shard=2, seed=7, progress=False,
                backend_label="http m")
    assert {s["source"] for s in m["shards"]} == {"cbs", "llm"} and m["theta_width"] == 6
    z = np.load(tmp_path / "cbs" / "5x5-0pct-2a" / "shard-0000.npz")
    assert z["theta"].shape[1:] == (2, 6) and z["labelled"].all() and len(z["step"]) > 0
    assert set(np.unique(z["cbs_actions"])) <= set(range(5))
    log = gzip.decompress((tmp_path / "cbs" / "5x5-0pct-2a" / "shard-0000.jsonl.gz").read_bytes()).decode().splitlines()
    assert len(log) == len(z["step"]) and json.loads(log[0])["reply"].startswith("Agent 1")
    y = np.load(tmp_path / "llm" / "5x5-0pct-2a" / "shard-0000.npz")
    assert len(y["step"]) >= 1 and y["positions"].shape[1:] == (2, 2)
    sent = len(chat_server.requests)
    manifest = (tmp_path / "manifest.json").read_bytes()
    again = collect(tmp_path, backend, cells, 2, episodes_per_shard=2, seed=7, progress=False, backend_label="x")
    assert len(chat_server.requests) == sent and again["states"] == m["states"]  # resumed: nothing re-run
    assert (tmp_path / "manifest.json").read_bytes() == manifest                # and nothing rewritten
    assert json.loads(manifest)["prompt"] == "auto"
    with pytest.raises(ConfigError, match="prompt is 'auto', this run's is 'paper'"):
        collect(tmp_path, backend, [(5, 0.0, 4)], 1, seed=7, progress=False, prompt="paper")  # no mixed data
    with pytest.raises(ConfigError, match="theta_kind is 'onehot'"):
        collect(tmp_path, backend, [(5, 0.0, 4)], 1, seed=7, progress=False, kind="dist")
    backend.close()


def test_collect_asks_with_the_prompt_it_is_given(tmp_path, chat_server):
    # local prompts need a backend that scores moves: over HTTP the run stops, so the prompt reached the session
    backend = HttpBackend(chat_server.url, "m", timeout_s=60)
    with pytest.raises(BackendError, match="local prompts need a backend that scores moves"):
        collect(tmp_path, backend, [(5, 0.0, 2)], 1, sources=["cbs"], seed=7, progress=False, prompt="local")
    backend.close()


def test_collect_llm_cli_over_http(tmp_path, chat_server, capsys):
    from llm_nar_ros.cli import main

    for _ in range(100):
        chat_server.push_completion("Agent 1: stay\nAgent 2: stay")
    rc = main(["collect-llm", "--out", str(tmp_path), "--cells", "5x5-0pct-2a", "--episodes", "1", "--sources", "cbs",
               "--backend", "http", "--base-url", chat_server.url, "--model", "m"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and out["shards"] == 1 and out["states"] > 0
    assert main(["collect-llm", "--out", str(tmp_path), "--cells", "5x5-zz", "--backend", "http", "--base-url",
                 chat_server.url, "--model", "m"]) == 2


def test_collect_llm_measures_into_a_fresh_directory_by_default(tmp_path, chat_server, capsys, monkeypatch):
    from llm_nar_ros.cli import main

    monkeypatch.chdir(tmp_path)
    for _ in range(100):
        chat_server.push_completion("Agent 1: stay\nAgent 2: stay")
    argv = ["collect-llm", "--cells", "5x5-0pct-2a", "--episodes", "1", "--sources", "cbs", "--backend", "http",
            "--base-url", chat_server.url, "--model", "m"]
    assert main(argv) == 0 and main(argv) == 0
    runs = sorted((tmp_path / "out" / "collect-llm").iterdir())
    assert len(runs) == 2 and all((r / "manifest.json").is_file() for r in runs)
    assert f"data: {Path('out') / 'collect-llm' / runs[0].name}/" in capsys.readouterr().err
