import os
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
    assert f"wrote {gif} ({len(durations)} frames, 11.2 s)" in result.stdout  # what the file holds
    result = watch("grasp red unicorn", "--model", str(model), "--output-dir", str(tmp_path / "no"))
    assert result.returncode != 0 and "unknown word 'unicorn'" in result.stderr
    assert not (tmp_path / "no").exists()
    for empty in ("", "  "):  # refused before an episode is played, not at the GIF's name
        result = watch(empty, "--model", str(model), "--output-dir", str(tmp_path / "no"))
        assert result.returncode != 0 and "the sentence is empty" in result.stderr and "episode 1" not in result.stdout
    assert not (tmp_path / "no").exists()
    result = watch("go left", "--model", str(tmp_path / "missing.zip"))
    assert result.returncode != 0 and "no model at" in result.stderr


def test_watch_in_a_window_plays_without_a_display_and_writes_no_gif(tmp_path):
    model = tiny_model(tmp_path / "agent")
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "go left", "--model", str(model), "--human", "--episodes", "2"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "SDL_VIDEODRIVER": "dummy"},
    )
    assert result.returncode == 0, result.stderr
    assert "episode 1:" in result.stdout and "episode 2:" in result.stdout
    assert not list(tmp_path.glob("*.gif"))


def test_watch_without_pygame_says_how_to_install_before_loading_the_model(tmp_path):
    broken = tmp_path / "broken.zip"
    broken.write_bytes(b"not a zip file")  # loading it first would fail otherwise
    block_pygame = "import sys, runpy; sys.modules['pygame'] = None; sys.argv = sys.argv[1:]; "
    block_pygame += "runpy.run_path(sys.argv[0], run_name='__main__')"
    result = subprocess.run(
        [sys.executable, "-c", block_pygame, str(SCRIPT), "go left", "--model", str(broken)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert result.returncode != 0
    assert 'pip install "sb3-imagine[render]"' in result.stderr and "Traceback" not in result.stderr
