"""Monte-Carlo sweeps of scenario families (``nsb-transport sweep``; ``scenarios/sweeps/README.md``).

``family`` (file format, ``load_family``), ``distributions``, ``sampling`` (sample k of a family),
``worker`` (one process running samples), ``backends`` (local processes, Dask), ``results``
(table, report, plots), ``command`` (the sub-command). Kept free of imports so that the CLI's
parser stays light.
"""
