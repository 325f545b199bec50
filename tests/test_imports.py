"""What importing the core costs: ``import qirl_torch`` must not import TorchRL (docs/torchrl.md)."""

import subprocess
import sys


def test_import_qirl_torch_does_not_import_torchrl():
    code = ("import sys, qirl_torch; import qirl_envs; "
            "print(sorted(m for m in ('torchrl', 'tensordict.nn', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]", out


def test_lazy_env_names_resolve_and_unknown_names_fail():
    import qirl_envs

    assert qirl_envs.TabularEnv.__name__ == "TabularEnv"
    assert "GridNavEnv" in dir(qirl_envs)
    try:
        qirl_envs.NoSuchEnv
    except AttributeError as err:
        assert "NoSuchEnv" in str(err)
    else:
        raise AssertionError("qirl_envs.NoSuchEnv should raise AttributeError")
