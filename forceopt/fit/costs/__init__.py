"""Cost terms of the fit: each returns residuals and their Jacobian w.r.t. the physical parameters."""

from forceopt.fit.costs.base import CostTerm, Residual
from forceopt.fit.costs.cone_penalty import ConePenalty
from forceopt.fit.costs.contact_anchor import ContactAnchor
from forceopt.fit.costs.magnitude import MagnitudePrior
from forceopt.fit.costs.reprojection import ReprojectionTerm
from forceopt.fit.costs.smoothness import SmoothnessPrior

__all__ = ["ConePenalty", "ContactAnchor", "CostTerm", "MagnitudePrior", "ReprojectionTerm", "Residual", "SmoothnessPrior"]
