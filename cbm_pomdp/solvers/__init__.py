"""POMDP optima with certified bounds: one registry, solvers that are configuration, ``solve(model)``.

The way in is :func:`cbm_pomdp.solve` (:mod:`cbm_pomdp.api`): it builds the registry's solver for the
model's kind and runs it.

==================== ==========================================================================
module               what it holds
==================== ==========================================================================
``registry``         :data:`METHODS` (literal table), :func:`make_solver` (what :func:`cbm_pomdp.solve` builds)
``pbvi``             :class:`RenewalPBVI`: Dinkelbach over point-based renewal bounds (CBM)
``hsvi_renewal``     :class:`RenewalHSVI`, :class:`RenewalSARSOP`: heuristic-search exploration of
                     the same renewal bounds
``hull_bound``       the hull lower bound of the renewal problem (a finite SSP over belief points)
``discounted``       the discounted maintenance POMDP as a flat finite POMDP (its methods)
``dinkelbach``       the outer iteration and its bound arithmetic (renewal SSP, gamma = 1)
``renewal_bounds``   the inner point-based bounds (plans above, sawtooth below)
``grid_lp``          :class:`GridLP`: the Freudenthal-grid LP lower bound and its controller
``grid_vi``          :class:`GridVI`: the same grid's bound by value iteration on refining grids
``controller_bound`` plans as long as the cycles (Gauss-Seidel backups, self-loops): an upper bound
``auto``             :class:`AutoMaintenance`: the policy solver, the grid and the plans, by measurement
``limits``           the shared check of the stopping settings
``info_bounds``      :class:`InformationBounds`: full-information and inspection-only optima
``combined``         :class:`CombinedBounds`: PBVI upper bound vs grid lower bound
``finite_methods``   the same methods for a generic :class:`~cbm_pomdp.finite.model.FinitePOMDP`
==================== ==========================================================================
"""
