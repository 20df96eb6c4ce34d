"""Tools that keep the documentation true to the code (not installed with the package).

``python -m docs_tools.results``: render or check the generated tables of
``docs/results.md`` and ``README.md`` from the CSVs of ``make demo``.
"""
