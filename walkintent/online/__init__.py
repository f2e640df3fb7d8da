"""Online decoding: frames in one at a time, intention decisions out, as on the walker."""

from walkintent.online.postprocess import (
    PAPER_FORBIDDEN,
    PAPER_MIN_DURATION_S,
    PostProcessor,
    postprocess,
)

__all__ = ["PAPER_FORBIDDEN", "PAPER_MIN_DURATION_S", "PostProcessor", "postprocess"]
