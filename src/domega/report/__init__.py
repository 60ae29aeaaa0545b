"""Reports: plots and a self-contained HTML page of a ``domega compare`` folder (no numerics)."""
