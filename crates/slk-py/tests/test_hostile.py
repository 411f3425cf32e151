"""Inputs a tester throws at the package: each used to crash the interpreter (stack overflow,
abort on allocation) or return NaN silently. Each now raises ``slk.InvalidValue``; every
reproducer runs in a subprocess, so a crash fails the test instead of killing pytest."""

import subprocess
import sys
import textwrap

import pytest

CASES = {
    "deep parentheses": "slk.stl.parse('(' * 5400 + 'x > 0' + ')' * 5400)",
    "deep negation": "slk.stl.parse('!' * 20000 + 'x > 0')",
    "deep always": "slk.stl.parse('always[0,1] ' * 20000 + 'x > 0')",
    "long flat conjunction": "slk.stl.parse(' && '.join(['x > 0'] * 19500)).robustness({'x': [1.0, 2.0]})",
    "huge simulation": "slk.simulate(1, 10**6)",
    "overflowing step": "slk.CartPole(1).step([0.0, 0.0, 0.0, 1e200], 0.0)",
    "quantiser range too wide": "slk.Link(quantization={'kind': 'uniform', 'bits': 8, 'lo': -1e308, 'hi': 1e308})",
    "NaN link power": "slk.Link(tx_power_w=float('nan'))",
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_hostile_input_raises_invalid_value_in_a_subprocess(name: str) -> None:
    code = textwrap.dedent(
        f"""
        import slk
        try:
            {CASES[name]}
        except slk.InvalidValue as e:
            print("InvalidValue:", e)
        else:
            print("no error")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, f"{name}: exit {out.returncode}\n{out.stderr[-2000:]}"
    assert out.stdout.startswith("InvalidValue:"), f"{name}: {out.stdout!r} {out.stderr[-500:]!r}"


def test_the_error_message_names_the_field() -> None:
    import slk

    with pytest.raises(slk.InvalidValue, match="tx_power_w"):
        slk.Link(tx_power_w=float("nan"))
    with pytest.raises(slk.InvalidValue, match="quantization.hi"):
        slk.Link(quantization={"kind": "uniform", "bits": 8, "lo": -1e308, "hi": 1e308})
    with pytest.raises(slk.InvalidValue, match=r"predicate `2 \* p > p` is not finite at sample 1"):
        slk.stl.parse("2 * p > p").robustness({"p": [1.0, 1.5e308]})
    monitor = slk.stl.Monitor(slk.stl.parse("2 * p > 2 * p"), ["p"])
    monitor.push([1.0])
    with pytest.raises(slk.InvalidValue, match="sample 1"):
        monitor.push([1.5e308])
    with pytest.raises(slk.InvalidValue, match="too deep"):
        slk.stl.parse("(" * 1000 + "x > 0" + ")" * 1000)
    assert issubclass(slk.InvalidValue, ValueError) and issubclass(slk.InvalidValue, slk.SlkError)
    assert issubclass(slk.FileError, OSError) and issubclass(slk.FileError, slk.SlkError)
