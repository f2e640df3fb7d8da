"""The ``walkintent`` command line (installed as the package ``walkintent_cli``)."""
