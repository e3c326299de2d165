"""Language: what an operator's instruction asks for, worded however the operator types it.

- :mod:`~sadiff_core.language.normalize`: spelling variants and typos mended against the
  words the scene and the skills use;
- :mod:`~sadiff_core.language.lexicon`: the words the readers know (object nouns, verbs,
  politeness);
- :mod:`~sadiff_core.language.roles`: which named object moves and which one it moves to;
- :mod:`~sadiff_core.language.paraphrase`: the paraphrase generator the skill classifier and
  the scope model are trained on (the benchmark's TEST families are kept out of it);
- :mod:`~sadiff_core.language.scope`: "none of these": does the instruction ask for anything
  the skills do, and which skill do its words suggest;
- :mod:`~sadiff_core.language.placeholders`: instruction templates with the episode's object
  phrases as placeholders (``{src}``, ``{obj:noun}``…).
"""
