"""``python -m lerobot_mate.presets [NAME]``: the path of preset NAME, or the list of presets."""

import sys

from lerobot_mate.presets import preset_names, preset_path

if len(sys.argv) > 1:
    print(preset_path(sys.argv[1]))
else:
    print("\n".join(preset_names()))
