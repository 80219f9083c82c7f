# renderer tests
