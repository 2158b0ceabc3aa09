"""Worked examples, each from the literature with its published parameters: the paper's CSTR
(:mod:`robustiol.examples.cstr`), a two-mass system (:mod:`~robustiol.examples.two_mass`), the
quadruple-tank process (:mod:`~robustiol.examples.quadtank`), a two-link planar arm
(:mod:`~robustiol.examples.two_link_arm`) and a continuous fermenter
(:mod:`~robustiol.examples.fermenter`)."""
