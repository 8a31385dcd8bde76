"""The batched engine: B crossing episodes stepped at once as numpy arrays.

Every array has a leading batch axis (one row per episode) and, for per-agent values,
an agent axis per role: pedestrians ``[B, n_ped]``, vehicles ``[B, n_veh]`` (n = 1 in
the paper's crossing). Each built-in layer has a batched form (its ``batched`` method);
a layer with only the per-episode protocol runs through
:class:`vpi_marl.batched.adapter.PerEpisodeAdapter`.
"""
