# dvrk backend and codec tests
