"""Real episodes: the file format, the one episode loop, the collector, the dataset reader and
the lineage of what a model learned from (with the random-only check).

May import: ``config``, ``env``, ``executors``, ``files``, ``models``, ``policies``, ``runs``,
``tracks``.
"""
