"""X_L (the GNN-NAR's per-agent features) as ``std_msgs/Float32MultiArray``, tied to episode and step.

Layout of a ``mapf/nar/features`` message for N agents and D features per agent (row-major, the usual
``MultiArrayLayout`` stride rule: ``dim[i].stride`` = product of the sizes of ``dim[i:]``):

==========  ==================================  ====  =========
index       label                               size  stride
==========  ==================================  ====  =========
``dim[0]``  ``agent``                           N     N * D
``dim[1]``  ``feature``                         D     D
``dim[2]``  ``episode=<id>;step=<k>``           1     1
==========  ==================================  ====  =========

``data_offset`` is 0 and ``data`` holds N * D floats: agent i's features are ``data[i * D:(i + 1) * D]``, in
the order of the fleet's ``robots`` parameter. The trailing size-1 dimension carries the episode id and step
index of the ``mapf/state`` the features were computed from (Float32MultiArray has no header); a size-1
dimension changes neither the element count nor the strides of the first two, so a generic reader that looks
only at ``dim[0]`` and ``dim[1]`` still sees a plain N x D matrix. The tag is parsed from its last ``;step=``,
so an episode id may itself contain ``;`` or ``=``.

``encode`` builds the message from a numpy array (``array.array('f', arr.tobytes())``: microseconds);
``decode`` checks every field and raises ``FeatureLayoutError`` (a ``ValueError``) naming the one at fault.
Nothing here uses rclpy: only the message classes of std_msgs.
"""

from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
from std_msgs.msg import Float32MultiArray, MultiArrayDimension, MultiArrayLayout

AGENT_LABEL = "agent"
FEATURE_LABEL = "feature"
_EPISODE_KEY = "episode="
_STEP_KEY = ";step="


class FeatureLayoutError(ValueError):
    """A features message (or array) whose layout, size or episode/step tag is not the documented one."""


@dataclass(frozen=True)
class Features:
    """A decoded features message: X_L of ``episode`` at ``step``, shape (agents, feature_dim), float32."""

    episode: str
    step: int
    x: np.ndarray

    @property
    def agents(self) -> int:
        return self.x.shape[0]

    @property
    def feature_dim(self) -> int:
        return self.x.shape[1]


def tag(episode: str, step: int) -> str:
    """The label of ``dim[2]``: ``episode=<id>;step=<k>``."""
    if not isinstance(episode, str) or not episode:
        raise FeatureLayoutError(f"features: episode must be a non-empty string, got {episode!r}")
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
        raise FeatureLayoutError(f"features: step must be an integer >= 0, got {step!r}")
    return f"{_EPISODE_KEY}{episode}{_STEP_KEY}{int(step)}"


def parse_tag(label: str) -> tuple[str, int]:
    """``episode=<id>;step=<k>`` -> (id, k); ``FeatureLayoutError`` naming ``dim[2].label`` otherwise."""
    where = "features layout: dim[2].label"
    if not label.startswith(_EPISODE_KEY) or _STEP_KEY not in label:
        raise FeatureLayoutError(f"{where} is {label!r}, expected 'episode=<id>;step=<k>'")
    episode, _, step = label[len(_EPISODE_KEY):].rpartition(_STEP_KEY)
    if not episode:
        raise FeatureLayoutError(f"{where} is {label!r}: empty episode id")
    if not step.isdigit() or not step.isascii():
        raise FeatureLayoutError(f"{where} is {label!r}: step {step!r} is not an integer >= 0")
    return episode, int(step)


def encode(x: np.ndarray, episode: str, step: int) -> Float32MultiArray:
    """X_L (agents, feature_dim) of ``episode`` at ``step`` -> a Float32MultiArray with the layout above."""
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise FeatureLayoutError(f"features: expected an (agents, feature_dim) array with both sizes >= 1, "
                                 f"got shape {x.shape}")
    n, d = x.shape
    label = tag(episode, step)
    x = np.ascontiguousarray(x, dtype=np.float32)
    layout = MultiArrayLayout(dim=[MultiArrayDimension(label=AGENT_LABEL, size=n, stride=n * d),
                                   MultiArrayDimension(label=FEATURE_LABEL, size=d, stride=d),
                                   MultiArrayDimension(label=label, size=1, stride=1)],
                              data_offset=0)
    msg = Float32MultiArray(layout=layout)
    msg.data = array.array("f", x.tobytes())
    return msg


def decode(msg: Float32MultiArray) -> Features:
    """Validate a features message and return its episode, step and a (agents, feature_dim) float32 copy."""
    dims = list(msg.layout.dim)
    if len(dims) != 3:
        raise FeatureLayoutError(f"features layout: dim has {len(dims)} entries, expected 3 "
                                 f"('{AGENT_LABEL}', '{FEATURE_LABEL}', 'episode=<id>;step=<k>')")
    for i, label in ((0, AGENT_LABEL), (1, FEATURE_LABEL)):
        if dims[i].label != label:
            raise FeatureLayoutError(f"features layout: dim[{i}].label is {dims[i].label!r}, expected {label!r}")
    n, d = dims[0].size, dims[1].size
    if n < 1:
        raise FeatureLayoutError(f"features layout: dim[0].size (agents) is {n}, expected >= 1")
    if d < 1:
        raise FeatureLayoutError(f"features layout: dim[1].size (features) is {d}, expected >= 1")
    if dims[2].size != 1:
        raise FeatureLayoutError(f"features layout: dim[2].size is {dims[2].size}, expected 1")
    for i, expected in ((0, n * d), (1, d), (2, 1)):
        if dims[i].stride != expected:
            raise FeatureLayoutError(f"features layout: dim[{i}].stride is {dims[i].stride}, expected {expected}")
    if msg.layout.data_offset != 0:
        raise FeatureLayoutError(f"features layout: data_offset is {msg.layout.data_offset}, expected 0")
    episode, step = parse_tag(dims[2].label)
    data = msg.data
    if isinstance(data, array.array) and data.typecode == "f":
        flat = np.frombuffer(data, dtype=np.float32)
    else:
        flat = np.asarray(data, dtype=np.float32)
    if flat.size != n * d:
        raise FeatureLayoutError(f"features: data has {flat.size} values, expected {n} agents x {d} features "
                                 f"= {n * d}")
    bad = int(np.count_nonzero(~np.isfinite(flat)))
    if bad:
        raise FeatureLayoutError(f"features: data has {bad} non-finite values (NaN or inf) of {n * d}")
    return Features(episode, step, flat.reshape(n, d).copy())
