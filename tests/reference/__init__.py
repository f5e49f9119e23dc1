"""Reference code used only by the tests: frozen copies of superseded code paths and the
independent FE models the solver is checked against (``fe_beam``, ``fe_annulus``)."""
