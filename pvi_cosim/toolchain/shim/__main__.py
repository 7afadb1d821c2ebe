"""`python -m pvi_cosim.toolchain.shim`: what a C host needs for the FMUs this interpreter builds."""

from pvi_cosim.toolchain.shim import describe

print(describe())
