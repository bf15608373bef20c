"""The topics of a ranger_est log and the message kind each carries.

=========================== ============ ===========================================
topic                       kind         one message per
=========================== ============ ===========================================
``/ranger/frames``          ``frame``    tick (raw frame, robot units)
``/ranger/truth``           ``truth``    tick (physical state, SI)
``/ranger/estimate/NAME``   ``estimate`` accepted tick of estimator NAME
``/ranger/error/NAME``      ``error``    accepted tick with truth (estimate - truth)
``/ranger/extra/CHANNEL``   ``extra``    telemetry reading of a channel with no frame field
=========================== ============ ===========================================

Each kind has the JSON Schema :func:`ranger_est.datasets.schema.schema_name` (``ranger_est.KIND.vN``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .schema import READABLE_VERSIONS, parse_schema_name, schema_name

FRAMES_TOPIC = "/ranger/frames"
TRUTH_TOPIC = "/ranger/truth"
ESTIMATE_PREFIX = "/ranger/estimate/"
ERROR_PREFIX = "/ranger/error/"
EXTRA_PREFIX = "/ranger/extra/"

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


def estimate_topic(name: str) -> str:
    """Topic of an estimator's output, ``/ranger/estimate/NAME``."""
    return ESTIMATE_PREFIX + _checked_name(name)


def error_topic(name: str) -> str:
    """Topic of an estimator's error against truth, ``/ranger/error/NAME``."""
    return ERROR_PREFIX + _checked_name(name)


def extra_topic(channel: str) -> str:
    """Topic of a telemetry channel kept by an import, ``/ranger/extra/CHANNEL``."""
    return EXTRA_PREFIX + _checked_name(channel)


def _checked_name(name: str) -> str:
    if not _NAME.match(name):
        raise ValueError(f"{name!r} cannot name a topic (letters, digits, _ . - only)")
    return name


def topic_kind(topic: str) -> str | None:
    """Message kind of a ranger_est topic (``frame``, ``truth``, ...), None for others."""
    if topic == FRAMES_TOPIC:
        return "frame"
    if topic == TRUTH_TOPIC:
        return "truth"
    for prefix, kind in ((ESTIMATE_PREFIX, "estimate"), (ERROR_PREFIX, "error"), (EXTRA_PREFIX, "extra")):
        if topic.startswith(prefix) and len(topic) > len(prefix):
            return kind
    return None


@dataclass
class ChannelInfo:
    """A channel of a log: topic, message kind and schema version (None: not a ranger_est one)."""

    topic: str
    kind: str | None
    schema: str
    version: int | None


def channel_kind(topic: str, schema: str, schema_encoding: str, message_encoding: str) -> tuple[str | None, int | None]:
    """Kind and schema version of a channel; ``ValueError`` when a ranger_est topic has the wrong schema.

    A ranger_est topic needs the schema of its kind (``ranger_est.KIND.vN``, N readable),
    schema encoding ``jsonschema`` and message encoding ``json``; any other topic is not a
    ranger_est one (kind and version None) and is ignored by the reader.
    """
    kind = topic_kind(topic)
    if kind is None:
        return None, None
    expected = f"{schema_name(kind, 1)[:-1]}N (jsonschema) with json messages"
    try:
        schema_kind, version = parse_schema_name(schema)
    except ValueError:
        schema_kind, version = None, None
    if schema_kind != kind:
        found = f"schema {schema!r}" if schema else "no schema"
        raise ValueError(f"{topic} has {found}; a ranger_est log needs {expected}")
    if version not in READABLE_VERSIONS:
        raise ValueError(
            f"{topic} uses schema {schema}; this library reads version(s) "
            f"{', '.join(map(str, READABLE_VERSIONS))} only"
        )
    if schema_encoding != "jsonschema" or message_encoding != "json":
        raise ValueError(
            f"{topic} has schema encoding {schema_encoding!r} and message encoding "
            f"{message_encoding!r}; a ranger_est log needs {expected}"
        )
    return kind, version
