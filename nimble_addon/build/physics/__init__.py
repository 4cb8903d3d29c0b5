"""Build-time quasi-static soft-tissue physics for the NIMBLE hand (numpy/scipy; see
docs/PHYSICS.md).

- ``fem``: stable Neo-Hookean tets (Smith et al. 2018): energy, gradient, PSD-projected Hessian.
- ``contact``: point-triangle distances, signed distance / winding numbers, penalty contacts.
- ``solver``: sparse Newton with backtracking line search on free vertices.
- ``hand``: the hand problem (muscle + skin tets, bone boundary conditions, coupling, contacts).
- ``dataset``: training poses and cached equilibrium shapes.
- ``learn``: local ridge regression of the pose correctives.
- ``metrics``: volume change, interpenetration, errors.
"""
