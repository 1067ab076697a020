import subprocess
import sys
from pathlib import Path

from PIL import Image
from stable_baselines3.common.env_util import make_vec_env

from sb3_imagine import ImagineDDPG, LearnedRewardCallback

SCRIPT = Path(__file__).parent.parent / "examples" / "watch.py"


def tiny_model(path: Path) -> Path:
    env = make_vec_env("playground_env:Playground-v1", n_envs=2, seed=0)
    model = ImagineDDPG("ImaginePolicy", env, buffer_size=5_000, batch_size=32, gradient_steps=2, seed=0)
    model.learn(4 * 50, callback=LearnedRewardCallback(imagination=None, first_reward_update=10**6))
    model.save(path)
    return path.with_suffix(".zip")


def watch(*arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *arguments], capture_output=True, text=True, timeout=300)


def test_watch_writes_a_gif_of_the_episode_and_refuses_unknown_words(tmp_path):
    model = tiny_model(tmp_path / "agent")
    gif = tmp_path / "gifs" / "grasp_red_tree.gif"
    # A test sentence the agent never heard: any sentence of known words can be watched.
    result = watch("grasp red tree", "--model", str(model), "--output-dir", str(gif.parent), "--fps", "5")
    assert result.returncode == 0, result.stderr
    assert "episode 1:" in result.stdout and "the social partner said" in result.stdout
    with Image.open(gif) as image:
        # Reset, 50 steps and the last frame held for a second, at 200 ms a frame (PIL merges identical frames).
        durations = []
        for index in range(image.n_frames):
            image.seek(index)
            durations.append(image.info["duration"])
    assert sum(durations) == (51 + 5) * 200
    result = watch("grasp red unicorn", "--model", str(model), "--output-dir", str(tmp_path / "no"))
    assert result.returncode != 0 and "unknown word 'unicorn'" in result.stderr
    assert not (tmp_path / "no").exists()
    for empty in ("", "  "):  # refused before an episode is played, not at the GIF's name
        result = watch(empty, "--model", str(model), "--output-dir", str(tmp_path / "no"))
        assert result.returncode != 0 and "the sentence is empty" in result.stderr and "episode 1" not in result.stdout
    assert not (tmp_path / "no").exists()
    result = watch("go left", "--model", str(tmp_path / "missing.zip"))
    assert result.returncode != 0 and "no model at" in result.stderr
