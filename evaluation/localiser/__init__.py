"""The localiser measured: offline replay of CARMEN and MCAP logs against ground truth
(`evaluate`, `logs`, `carmen`), seeded experiments on synthetic maps (`scenarios`, `synthmap`,
`raysim`), the thesis' own 6-heading filter as a yardstick (`thesis_filter`), and the full
simulator evaluation with every service (`simeval`, `simeval_geom`).

    python -m evaluation.localiser evaluate --map MAP.yaml --log LOG.mcap|LOG.carmen
    python -m evaluation.localiser simeval --world default --starts 20
"""
