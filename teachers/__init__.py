"""Teacher gaits for cpgwalk: the teacher CSV format, generators, and the offline learning command."""
