"""SE(3), its Lie algebra and spatial-algebra operators (docs/spatial_algebra.md)."""

from lie_opt._src.lie import Ad as Ad
from lie_opt._src.lie import Ad_apply as Ad_apply
from lie_opt._src.lie import Ad_dual as Ad_dual
from lie_opt._src.lie import Ad_dual_inv_apply as Ad_dual_inv_apply
from lie_opt._src.lie import Ad_inv as Ad_inv
from lie_opt._src.lie import ad as ad
from lie_opt._src.lie import ad_dual as ad_dual
from lie_opt._src.lie import ad_dual_apply as ad_dual_apply
from lie_opt._src.lie import ad_dual_product as ad_dual_product
from lie_opt._src.lie import bracket as bracket
from lie_opt._src.lie import compose as compose
from lie_opt._src.lie import cross as cross
from lie_opt._src.lie import exp as exp
from lie_opt._src.lie import exp_so3 as exp_so3
from lie_opt._src.lie import hat as hat
from lie_opt._src.lie import inverse as inverse
from lie_opt._src.lie import log as log
from lie_opt._src.lie import log_so3 as log_so3
from lie_opt._src.lie import small_matmul as small_matmul
from lie_opt._src.lie import spatial_inertia as spatial_inertia
from lie_opt._src.lie import transform_inertia as transform_inertia
from lie_opt._src.lie import twist_hat as twist_hat
from lie_opt._src.lie import twist_vee as twist_vee
from lie_opt._src.lie import vee as vee
