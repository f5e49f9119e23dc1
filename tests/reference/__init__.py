"""Reference code used only by the tests: frozen copies of superseded code paths, the
independent FE models the solver is checked against (``fe_beam``, ``fe_annulus``) and the
recording of seeded episodes that proves a refactor of the environment bit-identical
(``recording``)."""
