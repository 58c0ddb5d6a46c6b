"""Symbolic models of the BirthSIM robot (Herzig et al., Control Engineering Practice 2018).

One builder module per physical layer; each names the paper's equations it implements.
Only :mod:`.params` is importable without CasADi (and :mod:`.robot`, the robot file's schema and
validation, pure NumPy).
"""
