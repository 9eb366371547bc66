"""Imported last by a campaign's fork server: everything imported before it is frozen.

The local cluster's workers are forked from a fork server that imports distributed and the
experiments first (:data:`lct_ff.sim.campaign_dask.FORK_SERVER_PRELOAD`, this module last).
Importing this module calls :func:`gc.freeze`: every object alive now (the imported modules,
tens of thousands of objects) moves to the collector's permanent generation, which the
Python documentation recommends before forking without exec (a collection in a child would
otherwise touch, and so copy, every inherited page). The objects are the modules' own and
live as long as the process anyway; the server's exit then does not walk them either (its
interpreter teardown drops from about 0.3 s to a few ms with distributed loaded), and the
workers' own collections skip them.
"""
import gc

gc.freeze()
