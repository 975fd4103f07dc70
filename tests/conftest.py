import os
import sys
from pathlib import Path

# No test may reach a hub; MuJoCo renders offscreen.
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("TORCH_NUM_THREADS", "2")
sys.path.insert(0, str(Path(__file__).parent))
