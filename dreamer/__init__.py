"""EquiDreamer: the equivariant world model and actor-critic (§4), and the baselines (§5)."""
from .actor_critic import Actor, ActorCritic, Critic, lambda_returns
from .agent import Agent, make_agent
from .config import AGENTS, ModelConfig, fields
from .rssm import RSSM, State
from .world_model import EmbeddingPrediction, ImageReconstruction, WorldModel

__all__ = [
    "Agent", "make_agent", "AGENTS", "ModelConfig", "fields", "RSSM", "State", "WorldModel", "EmbeddingPrediction",
    "ImageReconstruction", "Actor", "Critic", "ActorCritic", "lambda_returns",
]
