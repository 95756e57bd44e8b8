"""sonar_fusion_experiments: the paper's experiments, apart from the product packages.

``table1`` (the CLI) runs ``experiment``, summarises with ``statistics``, writes ``report`` and
``figures``; ``pipeline`` simulates and fuses offline; ``pairs`` makes the worlds' start/goal
pairs; ``demo`` is the live demo over DDS; ``fuse_world`` fuses one world with every rule.
The only package of the suite that depends on all the others.
"""
