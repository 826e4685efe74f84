"""The only package that imports Ray: cluster start-up, actors, pools.

`runtime.inline` runs the same workers in-process and does not import Ray.
"""
