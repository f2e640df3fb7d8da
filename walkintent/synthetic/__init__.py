"""The synthetic smart-walker recording generator (``walkintent synth``): trials in the documented
format, rendered procedurally. Not to be confused with :mod:`walkintent.replay`, which replays
recorded trials through the online decoder (``walkintent simulate-trials``)."""
