import sys
from pathlib import Path

from hypothesis import settings

sys.path.insert(0, str(Path(__file__).parent))

# Property tests are deterministic (the same examples on every run and machine) and keep
# no example database in the shared tree; per-test settings add their example counts.
settings.register_profile("quadadrc", derandomize=True, database=None, deadline=None)
settings.load_profile("quadadrc")
