"""Every picture the suite draws, from arrays and records it is handed (matplotlib, Agg).

:mod:`pictures.samples` draws dataset samples (``show``) and retargeted motion
(``show-motion``); :mod:`pictures.slices` is the geometry of SDF slices through a body;
:mod:`pictures.method_slices` draws each method's slice for the leaderboard page;
:mod:`pictures.board` the leaderboard's plots; :mod:`pictures.planning` planning runs;
:mod:`pictures.curves` learning curves.
"""
