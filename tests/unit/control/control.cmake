# control unit tests (owner: lead)
