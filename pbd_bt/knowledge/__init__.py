"""Knowledge: the OWL affordance ontology (the only importer of owlready2) and name -> class mapping:
``ontology`` (classes, affordances, g_m / g_l / g_a, labels and skos:altLabel synonyms), ``names``
(open-vocabulary mapping of any label: ontology synonyms, WordNet 3.0 hypernyms, else the generic
HandledObject) and ``wordnet`` (a bounded reader of Debian's wordnet-base noun files).

Must not import any pipeline stage.
"""
