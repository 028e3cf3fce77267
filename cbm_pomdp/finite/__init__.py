"""The generic finite (PO)MDP toolkit: no maintenance semantics here.

=================== ==========================================================================
module              what it holds
=================== ==========================================================================
``model``           :class:`FinitePOMDP` (``T``, ``Z``, ``R``, discount, start belief, reward or cost)
``pomdp_io``        Cassandra's ``.POMDP`` reader/writer and the ``.alpha`` format
``pbvi``            point-based value iteration with lower (alpha vectors) and upper (FIB +
                    sawtooth) bounds; the array kernels it is built of
``hsvi``            heuristic search value iteration (HSVI2) and SARSOP-style sampling
``_hsvi_kernels``   numba kernels of the heuristic search (sawtooth upper bound, LP pruning)
``auto``            the ``auto`` method's rule: HSVI, then PBVI; or a finite horizon
``finite_horizon``  finite-horizon values (exact belief tree or point-based), for ``discount: 1``
``alpha``           :class:`AlphaVectorPolicy` (act, value, simulate, save)
``grid``            the Freudenthal triangulation of the belief simplex (barycentric coordinates)
``grid_bound``      the discounted grid LP bound and the fully observed MDP bound of a FinitePOMDP
``sparse_mdp``      :class:`SparseMDP` (semi-Markov, sparse rows) and its exact evaluation
``lp_mdp``          average-cost and discounted MDP LPs (cvxpy + Clarabel) with certified bounds
=================== ==========================================================================

The maintenance layer builds on these; nothing here imports it.
"""
