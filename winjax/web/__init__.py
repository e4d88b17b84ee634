"""Pages served to a browser (viser): the demonstration recorder and the rollout and demo viewer.

They need the ``web`` extra (``pip install 'winjax[web]'``); importing this package does not.
"""
