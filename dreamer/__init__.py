"""EquiDreamer: the equivariant world model and actor-critic (§4), and the baselines (§5)."""
from .actor_critic import Actor, ActorCritic, Critic, lambda_returns
from .agent import Agent
from .config import AGENTS, AgentSpec, EncoderConfig, ModelConfig, TrainConfig, regular_fields
from .rssm import RSSM, State
from .spaces import Spaces
from .world_model import EmbeddingPrediction, ImageReconstruction, WorldModel

__all__ = [
    "Agent", "AGENTS", "AgentSpec", "ModelConfig", "EncoderConfig", "TrainConfig", "regular_fields", "Spaces",
    "RSSM", "State", "WorldModel", "EmbeddingPrediction", "ImageReconstruction", "Actor", "Critic",
    "ActorCritic", "lambda_returns",
]
