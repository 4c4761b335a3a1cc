"""ail: adversarial imitation learning with configurable discriminator-reward shapes."""

from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent
CONF_DIR = PROJECT_ROOT / "conf"
EXPERTS_DIR = PROJECT_ROOT / "experts"
