"""A linear policy u = -K (obs - x_e) trained by examples/train_linear_policy.py (150 generations of 32 x 4 episodes, 641 s, best mean return -0.6459, episodes survived 100%).

Score it beside the built-in controllers, at the period and actuator bounds it was trained with (LQR
designed for that period):
    spatialpend benchmark --quick --controllers lqr,examples/trained_linear_policy.py:TrainedLinearPolicy \
        --set simulation.control_period_s=0.001 --set lqr.design=discrete \
        --set simulation.tau2_max_Nm=10.0 --set simulation.f5_max_N=50.0
"""
from spatialpend_cli.control.network import NetworkPolicy

POLICY = {'layers': [{'weight': [[2.8722126796474976, -6.098075640491511, -7.455029461975199, 253.5485466395547, 5.019518583537059, -4.697993270671978, -3.295121550650509, 31.93440035948891], [-5.105214847357094, 45.419845264836795, 520.6272376408499, -271.9084614932585, -5.109915981980026, 98.24225528074034, 101.57987381633123, -2.555766937076634]], 'bias': [0.0, 0.0], 'activation': 'identity'}], 'observation_mean': [1.5707963267948966, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 'observation_std': [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0], 'observation_clip': float('inf'), 'action_low': [float('-inf'), float('-inf')], 'action_high': [float('inf'), float('inf')], 'action_scale': [1.0, 1.0]}


class TrainedLinearPolicy(NetworkPolicy):
    """The policy above as a controller (control/network.py), for `--controller <this file>:TrainedLinearPolicy`."""

    name = 'trained_linear'

    @classmethod
    def from_config(cls, cfg):
        return cls.from_dict(POLICY)
