"""Pictures of episodes: final-frame images (for TensorBoard and reports) and GIF animations."""

from hybridnav.rendering.episode import EpisodeTrace, episode_frames, render_episode_image, save_episode

__all__ = ["EpisodeTrace", "episode_frames", "render_episode_image", "save_episode"]
