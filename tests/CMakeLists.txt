# integration tests and end-to-end scripts.
