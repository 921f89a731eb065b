"""One module per benchmark, each with ``run() -> dict[str, float]`` (see :mod:`pitrepro.bench`)."""
