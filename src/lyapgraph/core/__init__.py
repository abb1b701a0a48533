"""Options and their checks, files we own, the process pool."""
