# vision tests
