"""Modal parameters from a measured FRF matrix.

Rooms
    :mod:`~ident.identification.modal.plscf`
        pLSCF (PolyMAX) poles per model order, the stabilization diagram, the physical poles.
    :mod:`~ident.identification.modal.lsfd`
        LSFD residues for given poles, and the poles refined with the residues eliminated.
    :mod:`~ident.identification.modal.second_order`
        The structured second-order fit of a full 6×6 transmissibility (D0 = M⁻¹K, D1 = M⁻¹C).
    :mod:`~ident.identification.modal.peaks`
        CMIF peak picking with half-power damping.
    :mod:`~ident.identification.modal.weights`, :mod:`~ident.identification.modal.mac`
        Least-squares weights (noise from the data); the modal assurance criterion.
    :mod:`~ident.identification.modal.estimate`
        :func:`~ident.identification.modal.estimate.estimate_modes`, which runs the stages, and its
        result types.

Which estimator gives the final numbers (f_d, f_n, ζ, shape and their standard deviations)
    Always first: pLSCF over the model orders, its stabilization diagram and the automatic selection
    of physical poles; without a stable pole in the band the estimate stops there (``InputError``).

    * Full 6×6 transmissibility (all six outputs and inputs, in DOF order), ``refine=True`` — the
      case of every acceptance campaign and of ``isobench ident modal``/``compare`` on six runs: the
      **structured second-order fit**.  It starts from its own linear least-squares solution
      (−ω²H = (iωD1 + D0)(I − H)), not from the pLSCF poles, and its poles, eigenvector shapes and
      Gauss–Newton standard deviations are the reported modes; the synthesis is the fitted
      second-order model.  pLSCF supplies the stabilization diagram and the cross-check (each mode's
      ``n_orders`` is that of the pLSCF cluster within 5 % of its pole, 0 when none is); LSFD
      residues at the fitted poles are kept as ``ModalEstimate.fit``; CMIF peak picking is a second
      cross-check.  No shape spread is estimated (``std_shape`` NaN).
    * Any other matrix (one or a few input columns, a subset of outputs), ``refine=True``: the
      pLSCF cluster poles refined by weighted nonlinear least squares with the LSFD residues
      eliminated (:func:`~ident.identification.modal.lsfd.refine_poles`), shapes from the LSFD
      residues projected on the pLSCF participation vectors, standard deviations from the refinement's
      Gauss–Newton covariance, shape spread from LSFD repeated at each stable order's pole.
    * ``refine=False``: the pLSCF cluster poles (median over the stable orders) with LSFD shapes;
      their standard deviations are not estimated (NaN).

A standard deviation that is not known is NaN (``null`` in JSON), never 0.
"""
