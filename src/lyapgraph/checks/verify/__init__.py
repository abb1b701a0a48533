"""The formal verifier: sound bounds over boxes and a branch-and-bound prover for a node's
funnel, its edges and its queries' last hops.

The proofs are about the functions the execution really runs: the policy's float32 weights
evaluated as exact real arithmetic plus a bound on float32's rounding, the system's dynamics
through its interval enclosure, and the Lyapunov net V = GELU(z(x - x_eq)). The package, in
the order its modules import each other:

- :mod:`.rounding`: the float64 pad every bound is widened by, float32's unit roundoff;
- :mod:`.activations`: one bound object per activation (value, interval image, linear
  relaxation, derivative range, float32 rounding) and :func:`layers_of`;
- :mod:`.bounds`: interval, linear (CROWN), gradient and directional bounds of an MLP over
  boxes, and the policy's float32 rounding;
- :mod:`.certificates`: the neural V (:class:`Funnel`) and the quadratic certificate
  (:class:`Quadratic`) on the closed loop's bounds;
- :mod:`.bnb`: branch and bound over boxes (bands, the top level, the paper's claim, step
  bounds);
- :mod:`.proofs`: node proofs, the goal's last hop, proof rows and the proof store.

Every prover takes the verifier's options whole (:class:`~lyapgraph.core.params.VerifyParams`).
"""

from .activations import (GELU, IDENTITY, MODULES, Activation, Gelu, Identity, Layer, Leaky, Tanh,
                          activation_of, layers_of)
from .bnb import (DECREASE, OUT, TERMINAL, Certificate, Claim, Proof, band_steps, border_points,
                  initial_grid, inscribed_radius, measured, prove_band, prove_claim, prove_top,
                  region, split)
from .bounds import (crown, directional_bounds, dot_up, forward, gradient_bounds, ibp,
                     output_bounds, policy_rounding)
from .certificates import (Funnel, Quadratic, closed_loop, closed_loop_bounds, decrease_bounds,
                           flow_bound, jacobian, lyapunov_matrix, quadratic_of, z_and_grad)
from .proofs import (REVISION, NodeProof, ellipsoid_volume, funnel_digest, node_funnel,
                     proof_problem, proof_row, prove_goal_hop, prove_neural, prove_node,
                     prove_nodes, prove_quadratic, quadratic_terminal, read_proof, robustness,
                     save_proof, terminal_boxes, terminal_inside)
from .rounding import EPS32, PAD

gelu, gelu_prime, gelu_prime_bounds = GELU.value, GELU.grad, GELU.derivative

__all__ = [
    "DECREASE", "EPS32", "GELU", "IDENTITY", "MODULES", "OUT", "PAD", "REVISION", "TERMINAL",
    "Activation", "Certificate", "Claim", "Funnel", "Gelu", "Identity", "Layer", "Leaky",
    "NodeProof", "Proof", "Quadratic", "Tanh", "activation_of", "band_steps", "border_points",
    "closed_loop", "closed_loop_bounds", "crown", "decrease_bounds", "directional_bounds",
    "dot_up", "ellipsoid_volume", "flow_bound", "forward", "funnel_digest", "gelu",
    "gelu_prime", "gelu_prime_bounds", "gradient_bounds", "ibp", "initial_grid",
    "inscribed_radius", "jacobian", "layers_of", "lyapunov_matrix", "measured", "node_funnel",
    "output_bounds", "policy_rounding", "proof_problem", "proof_row", "prove_band",
    "prove_claim", "prove_goal_hop", "prove_neural", "prove_node", "prove_nodes",
    "prove_quadratic", "prove_top", "quadratic_of", "quadratic_terminal", "read_proof",
    "region", "robustness", "save_proof", "split", "terminal_boxes", "terminal_inside",
    "z_and_grad",
]
