"""Pure-torch networks ported from upstream grasp detectors (no compiled extension).

``pointops``: PointNet++ point ops with the CUDA kernels' semantics;
``graspnet``: GraspNet-baseline; ``sbg``: Scale-Balanced-Grasp. Import the
submodules directly; this package imports nothing so that it stays light.
"""
