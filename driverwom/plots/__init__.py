"""The figures ``evaluate --plots`` and ``calibrate --plots`` write, and their index page:
summary figures (``summary``), per-recording figures in appendix D's layout (``recording``),
path-loss fit figures (``calibration``), the page (``index``), planning and writing a folder
of them (``plotset``), ``--plots-for`` (``selection``, free of matplotlib so that parsing a
command line does not import it)."""
