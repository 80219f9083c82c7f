# Benchmarks report figures; they are built with the tests but are not CTest tests.
