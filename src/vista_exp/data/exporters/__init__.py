"""Writers of an episode store in other projects' formats (vista-export)."""
