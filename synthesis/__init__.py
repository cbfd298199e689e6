"""Gains from semidefinite programs: the switched synthesis of the table designs.

Between ``symbolic`` (the plant family, the design registry) and ``codegen`` (which emits
the tables as C): ``problem`` turns a model into the numbers the solver sees, ``switched``
solves them (``sdp`` on Clarabel, ``enclosure`` for the delay-dependent matrices), ``store``
finds committed or cached tables or solves them.
"""
