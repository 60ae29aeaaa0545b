"""Kernel templates: Python files read as text and assembled by :mod:`domega.estimator.build`.

Each template imports the names the generator supplies (the BRDF, and for the cut its
enclosure) from :mod:`._placeholders`; :func:`domega.estimator.build.generate` drops that import
and puts the generated definitions ahead of the template's text. The templates are never imported as modules
by the package.
"""
