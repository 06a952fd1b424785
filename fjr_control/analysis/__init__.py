"""Reading recorded runs, their metrics and figures (``fjr analyze``)."""
