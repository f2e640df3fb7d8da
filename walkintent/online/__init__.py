"""Online decoding: frames in one at a time, intention decisions out, as on the walker."""

from walkintent.online.decoder import Decision, FrameError, StreamingDecoder
from walkintent.online.postprocess import (
    PAPER_FORBIDDEN,
    PAPER_MIN_DURATION_S,
    PostProcessor,
    postprocess,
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
    decision_record,
    postprocessor_for,
    run_stream,
    stream_decisions,
)

__all__ = [
    "PAPER_FORBIDDEN",
    "PAPER_MIN_DURATION_S",
    "Decision",
    "FrameError",
    "FrameSource",
    "PostProcessor",
    "StreamSummary",
    "StreamingDecoder",
    "camera_frames",
    "decision_record",
    "downsample",
    "open_source",
    "postprocess",
    "postprocessor_for",
    "run_stream",
    "stream_decisions",
    "video_frames",
]
