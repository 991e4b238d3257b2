"""Host script of fmus_test.py (run in a fresh process by the test that names it)."""
import sys
class _Block:
    # the FMU must need neither the project's package nor pythonfmu: refuse both
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("components", "pythonfmu", "pythonfmu3", "scenarios"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, _Block())
