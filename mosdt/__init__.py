"""MOSDT (paper section 3): decentralized students, a centralized teacher made of them, CBE, PSD.

``mosdt.config.MOSDTConfig`` (variants, observation mode), ``mosdt.model.MOSDT`` (networks),
``mosdt.losses`` (Eq. 1, 3, 4, 5), ``mosdt.algorithm.MOSDTAlgorithm`` and ``train`` (the shared
``mosdb.offline`` loop), ``mosdt.policy.MOSDTPolicy`` (execution with a key/value cache),
``mosdt.params`` (Table 4 counts). Nothing is imported here, so ``import mosdt.config`` stays cheap.
"""
