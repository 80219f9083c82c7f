# sim backend tests
