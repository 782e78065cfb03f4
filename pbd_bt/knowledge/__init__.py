"""Knowledge: the OWL affordance ontology (the only importer of owlready2) and name -> class mapping.

Must not import any pipeline stage.
"""
