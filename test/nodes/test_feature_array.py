"""X_L as std_msgs/Float32MultiArray: the documented layout, a lossless round trip, bad layouts named."""

import array
import re

import numpy as np
import pytest
from std_msgs.msg import Float32MultiArray, MultiArrayDimension

from llm_nar_ros.nodes.feature_array import FeatureLayoutError, decode, encode, parse_tag, tag


def features(n=4, d=128, seed=0):
    return np.random.default_rng(seed).standard_normal((n, d)).astype(np.float32)


def test_layout_is_agent_by_feature_tagged_with_episode_and_step():
    msg = encode(features(4, 128), "room-4-0001", 7)
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    assert dims == [("agent", 4, 512), ("feature", 128, 128), ("episode=room-4-0001;step=7", 1, 1)]
    assert msg.layout.data_offset == 0
    assert isinstance(msg.data, array.array) and msg.data.typecode == "f" and len(msg.data) == 512


@pytest.mark.parametrize("n,d", [(1, 1), (4, 128), (16, 7)])
def test_round_trip_is_exact(n, d):
    x = features(n, d)
    out = decode(encode(x, "ep-1", 3))
    assert (out.episode, out.step, out.agents, out.feature_dim) == ("ep-1", 3, n, d)
    assert out.x.dtype == np.float32 and np.array_equal(out.x, x)
    # Row i is agent i's features.
    assert np.array_equal(np.frombuffer(encode(x, "e", 0).data, np.float32)[(n - 1) * d:n * d], x[n - 1])


def test_round_trip_after_serialisation():
    from rclpy.serialization import deserialize_message, serialize_message

    x = features(3, 16)
    msg = deserialize_message(serialize_message(encode(x, "e;step=9=x", 12)), Float32MultiArray)
    out = decode(msg)
    # The tag is split at its last ';step=': an episode id may contain ';' and '='.
    assert (out.episode, out.step) == ("e;step=9=x", 12) and np.array_equal(out.x, x)


def test_float64_and_non_contiguous_input_are_converted():
    x = np.arange(24, dtype=np.float64).reshape(6, 4)[::2]
    out = decode(encode(x, "e", 0))
    assert np.array_equal(out.x, x.astype(np.float32))


def test_decode_accepts_a_plain_list_of_floats():
    msg = encode(features(2, 3), "e", 1)
    msg.data = [float(v) for v in msg.data]
    assert decode(msg).x.shape == (2, 3)


@pytest.mark.parametrize("x,episode,step,match", [
    (np.zeros(5, np.float32), "e", 0, "shape (5,)"),
    (np.zeros((0, 4), np.float32), "e", 0, "shape (0, 4)"),
    (np.zeros((2, 4), np.float32), "", 0, "episode"),
    (np.zeros((2, 4), np.float32), "e", -1, "step"),
])
def test_encode_rejects_bad_input(x, episode, step, match):
    with pytest.raises(FeatureLayoutError, match=re.escape(match)):
        encode(x, episode, step)


def _broken(change):
    msg = encode(features(4, 8), "ep-1", 2)
    change(msg)
    return msg


def _set(i, **fields):
    def change(msg):
        for k, v in fields.items():
            setattr(msg.layout.dim[i], k, v)
    return change


@pytest.mark.parametrize("change,field", [
    (lambda m: setattr(m.layout, "dim", m.layout.dim[:2]), "dim has 2 entries"),
    (lambda m: m.layout.dim.append(MultiArrayDimension(label="x", size=1, stride=1)), "dim has 4 entries"),
    (_set(0, label="robot"), "dim[0].label is 'robot'"),
    (_set(1, label="features"), "dim[1].label is 'features'"),
    (_set(0, size=0, stride=0), "dim[0].size (agents) is 0"),
    (_set(1, size=0, stride=0), "dim[1].size (features) is 0"),
    (_set(2, size=2), "dim[2].size is 2"),
    (_set(0, stride=31), "dim[0].stride is 31, expected 32"),
    (_set(1, stride=4), "dim[1].stride is 4, expected 8"),
    (_set(2, stride=0), "dim[2].stride is 0, expected 1"),
    (lambda m: setattr(m.layout, "data_offset", 3), "data_offset is 3"),
    (_set(2, label="ep-1"), "dim[2].label is 'ep-1'"),
    (_set(2, label="episode=;step=2"), "empty episode id"),
    (_set(2, label="episode=e;step=two"), "step 'two'"),
    (_set(2, label="episode=e;step=-1"), "step '-1'"),
    (lambda m: setattr(m, "data", m.data[:-1]), "data has 31 values, expected 4 agents x 8 features = 32"),
    # A consistent layout for 5 agents with the data of 4: the size check catches it.
    (lambda m: (_set(0, size=5, stride=40)(m)), "data has 32 values, expected 5 agents x 8 features = 40"),
])
def test_decode_names_the_bad_field(change, field):
    with pytest.raises(ValueError, match=re.escape(field)):
        decode(_broken(change))


def test_tag_helpers_round_trip():
    assert parse_tag(tag("room-4-0001", 0)) == ("room-4-0001", 0)
    assert tag("e", np.int64(5)) == "episode=e;step=5"
