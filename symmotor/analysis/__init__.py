"""Stability analysis: equilibria, spectra, Lyapunov certificates, cycle maps, the
lambda map, gating regimes, rest-point maps, continuation and bifurcations, the stability
of a reach, outcomes of two-context runs, the two-state model."""
from symmotor.analysis import stability as _stability
from symmotor.analysis import armlinear as _armlinear
from symmotor.analysis import atrest as _atrest
from symmotor.analysis import restspectrum as _restspectrum
from symmotor.analysis import cyclemap as _cyclemap
from symmotor.analysis import fixedpoint as _fixedpoint
from symmotor.analysis import lambdamap as _lambdamap
from symmotor.analysis import regimes as _regimes
from symmotor.analysis import restpoint as _restpoint
from symmotor.analysis import continuation as _continuation
from symmotor.analysis import simplified as _simplified
from symmotor.analysis import diagnostics as _diagnostics
from symmotor.analysis import retention as _retention
from symmotor.analysis import twostate as _twostate
from symmotor.analysis import reach as _reach
from symmotor.analysis.stability import *  # noqa: F401,F403
from symmotor.analysis.armlinear import *  # noqa: F401,F403
from symmotor.analysis.atrest import *  # noqa: F401,F403
from symmotor.analysis.restspectrum import *  # noqa: F401,F403
from symmotor.analysis.cyclemap import *  # noqa: F401,F403
from symmotor.analysis.fixedpoint import *  # noqa: F401,F403
from symmotor.analysis.lambdamap import *  # noqa: F401,F403
from symmotor.analysis.regimes import *  # noqa: F401,F403
from symmotor.analysis.restpoint import *  # noqa: F401,F403
from symmotor.analysis.continuation import *  # noqa: F401,F403
from symmotor.analysis.simplified import *  # noqa: F401,F403
from symmotor.analysis.diagnostics import *  # noqa: F401,F403
from symmotor.analysis.retention import *  # noqa: F401,F403
from symmotor.analysis.twostate import *  # noqa: F401,F403
from symmotor.analysis.reach import *  # noqa: F401,F403

__all__ = [*_stability.__all__, *_armlinear.__all__, *_atrest.__all__, *_restspectrum.__all__, *_cyclemap.__all__, *_fixedpoint.__all__, *_lambdamap.__all__, *_regimes.__all__, *_restpoint.__all__, *_continuation.__all__, *_simplified.__all__, *_diagnostics.__all__, *_retention.__all__, *_twostate.__all__, *_reach.__all__]
