"""Symbolic distillation of a trained GraphMatic layer (the paper's next step): record phi_e and phi_v, fit
expressions to them, and run the distilled layer in place of the MLPs.

Needs the optional extra ``symbolic`` (``pip install -e ".[symbolic]"``: pyoperon, gplearn, sympy) for the fits;
the recorder needs only the package.
"""

from graphmatic_pl.symbolic.record import Records, record, varying_columns

__all__ = ["Records", "record", "varying_columns"]
