# lock-step simulation benchmark
