"""Saving and loading a lifelong learner: one home for the model file and everything that goes into it.

- :mod:`~sb3_xdomain.cdpgella.persistence.model`: :class:`~sb3_xdomain.cdpgella.persistence.model.ModelPersistence`,
  the ``save``/``load`` and ``get_parameters``/``set_parameters`` of the algorithm, and what a file may set;
- :mod:`~sb3_xdomain.cdpgella.persistence.state_dicts`: the knowledge's nested state as a flat state dict of tensors,
  and the escaping of task names in its keys;
- :mod:`~sb3_xdomain.cdpgella.persistence.serialization`: the zip file itself (SB3's layout), every attribute as
  data (no pickle), and the bounds that keep a crafted file from exhausting memory.

How a knowledge base checks and restores its own arrays is the knowledge base's (:mod:`sb3_xdomain.knowledge.state`),
as a torch module's ``state_dict`` is the module's. Nothing is re-exported here: :mod:`~sb3_xdomain.cdpgella.policies`
uses the state-dict keys, and ``model`` uses the policies.
"""
