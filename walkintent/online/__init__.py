"""Online decoding: frames in one at a time, intention decisions out, as on the walker."""

from walkintent.online.decoder import Decision, FrameError, StreamingDecoder, torch_threads
from walkintent.online.filter import FilterParams, ProbabilisticFilter
from walkintent.online.postprocess import (
    PAPER_FORBIDDEN,
    PAPER_MIN_DURATION_S,
    PostProcessor,
    postprocess,
)
from walkintent.online.rules import (
    RULES,
    DecisionRule,
    RawArgmax,
    decision_rule,
    list_rules,
    register_rule,
)
from walkintent.online.sources import (
    FrameSource,
    camera_frames,
    downsample,
    open_source,
    video_frames,
)
from walkintent.online.stream import (
    StreamSummary,
    configured_rule,
    decision_record,
    postprocessor_for,
    rule_for,
    run_stream,
    stream_decisions,
)

__all__ = [
    "PAPER_FORBIDDEN",
    "PAPER_MIN_DURATION_S",
    "RULES",
    "Decision",
    "DecisionRule",
    "FilterParams",
    "FrameError",
    "FrameSource",
    "PostProcessor",
    "ProbabilisticFilter",
    "RawArgmax",
    "StreamSummary",
    "StreamingDecoder",
    "camera_frames",
    "configured_rule",
    "decision_record",
    "decision_rule",
    "downsample",
    "list_rules",
    "open_source",
    "postprocess",
    "postprocessor_for",
    "register_rule",
    "rule_for",
    "run_stream",
    "stream_decisions",
    "torch_threads",
    "video_frames",
]
