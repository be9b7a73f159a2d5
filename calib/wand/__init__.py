"""Paper 002 (Zhang, Chen, Ye, Che): a camera pair from a moving three-marker wand.

``markers`` (blobs -> labelled A, B, C), ``closed_form`` (F -> f -> E -> R, T -> scale, cost),
``motion`` (degenerate wand motions), ``evolution`` (the annealed evolution strategy),
``adjust`` (bundle adjustment with the bar length), ``calibration`` (the entry point).
"""
