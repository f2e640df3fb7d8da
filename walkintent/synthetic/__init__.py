"""The synthetic smart-walker recording generator (``walkintent synth``): trials in the documented
format, rendered procedurally. Not to be confused with :mod:`walkintent.replay`, which replays
recorded trials through the online decoder (``walkintent simulate-trials``)."""

from pathlib import Path

from walkintent.data.default import register_default_generator


def generate_default_dataset(out_dir: Path, **options: object) -> object:
    """The default dataset's generator, imported only when a generation is needed."""
    from walkintent.synthetic.generator import generate_dataset

    return generate_dataset(out_dir, **options)  # type: ignore[arg-type]


# walkintent.data cannot import this package (it sits below it): hand it the generator.
register_default_generator(generate_default_dataset)
