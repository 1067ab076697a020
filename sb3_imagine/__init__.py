"""IMAGINE on Stable-Baselines3: language goals, goal imagination and a learned reward function."""

from sb3_imagine.imagination import IMAGINATION_METHODS, GoalImagination, construction_grammar_heuristic, imagine_goals
from sb3_imagine.language import Vocabulary

__version__ = "0.1.0"

__all__ = ["IMAGINATION_METHODS", "GoalImagination", "Vocabulary", "construction_grammar_heuristic", "imagine_goals"]
