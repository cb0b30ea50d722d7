"""llm.backends.backend_options: the one check of a backend's settings, naming the field at fault."""

import pytest

from llm_nar_ros.core.errors import ConfigError
from llm_nar_ros.llm.backends import BackendOptionError, backend_options


def test_embedded_and_http_options():
    assert backend_options("embedded") == ("embedded", {"model_path": None, "threads": 1, "timeout_s": 30.0,
                                                        "decoding": "constrained", "dtype": "auto",
                                                        "adapt_timeout": True})
    name, opts = backend_options("embedded", model_path="", seed=3, hidden_states=True, base_url="ignored")
    assert opts["model_path"] is None and opts["seed"] == 3 and opts["hidden_states"] and "base_url" not in opts
    assert backend_options("http", base_url="http://h:1/v1", model="m", seed=None, threads=0) == (
        "http", {"base_url": "http://h:1/v1", "model": "m", "api_key_env": "OPENAI_API_KEY", "timeout_s": 30.0,
                 "seed": None})


@pytest.mark.parametrize("name,settings,field", [
    ("grpc", {}, "backend"),
    ("http", {"model": "m"}, "base_url"),
    ("http", {"base_url": "http://h/v1"}, "model"),
    ("http", {"base_url": "ftp://h/v1", "model": "m"}, "base_url"),
    ("http", {"base_url": "http://h/v1", "model": "m", "timeout_s": 0}, "timeout_s"),
    ("embedded", {"timeout_s": float("nan")}, "timeout_s"),
    ("embedded", {"threads": 0}, "threads"),
    ("embedded", {"decoding": "beam"}, "decoding"),
    ("embedded", {"dtype": "float16"}, "dtype"),
])
def test_a_bad_setting_names_its_field(name, settings, field):
    with pytest.raises(BackendOptionError) as info:
        backend_options(name, **settings)
    assert info.value.field == field and isinstance(info.value, ConfigError)
