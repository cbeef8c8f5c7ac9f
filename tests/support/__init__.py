"""Helpers shared by the test modules, imported as ``tests.support.<module>``: reference problems with
their known answers (``problems``), hypothesis strategies (``strategies``), hand-built merge worlds
(``merge_worlds``), safety models (``safety_models``) and the repository's paths (``paths``)."""
