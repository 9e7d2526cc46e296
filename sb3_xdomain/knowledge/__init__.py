"""The learned knowledge of the lifelong learners: the knowledge base ``L, Ψ_g, s_t`` (paper §5) and its routing.

- :mod:`~sb3_xdomain.knowledge.knowledge_base`: :class:`KnowledgeBase`, the factorisation θ_t = Ψ_g L s_t;
- :mod:`~sb3_xdomain.knowledge.statistics`: the per-group sufficient statistics of eq. 5;
- :mod:`~sb3_xdomain.knowledge.update_rules`: the updates of L and Ψ_g (eq. 6–7, damped exact solves);
- :mod:`~sb3_xdomain.knowledge.encoding`: the Lasso, the fitted projection of a new group, revived columns;
- :mod:`~sb3_xdomain.knowledge.validation`, :mod:`~sb3_xdomain.knowledge.state`: checks and state dicts;
- :mod:`~sb3_xdomain.knowledge.guards`: the supported scale of α_t, Γ_t and clear errors where float64 ends;
- :mod:`~sb3_xdomain.knowledge.lifelong`: :class:`LifelongKnowledge`, the task registry and the sharing modes.
"""

from sb3_xdomain.knowledge.knowledge_base import MU_DEFAULT, KnowledgeBase
from sb3_xdomain.knowledge.lifelong import SHARING_MODES, LifelongKnowledge
from sb3_xdomain.knowledge.update_rules import UPDATE_RULES
from sb3_xdomain.knowledge.validation import CODE_PRIORS, PSI_INITS

__all__ = ["CODE_PRIORS", "MU_DEFAULT", "PSI_INITS", "SHARING_MODES", "UPDATE_RULES", "KnowledgeBase",
           "LifelongKnowledge"]
