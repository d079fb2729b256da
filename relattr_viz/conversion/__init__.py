"""The steps of the convert stage (:mod:`relattr_viz.conversion.pipeline` runs them in this order):

- :mod:`.options`: what a conversion is asked to do, and what it reports;
- :mod:`.selection`: which of a source's frames are kept, and why the others are not;
- :mod:`.worker`: decoding, undistorting and encoding a kept frame, in worker processes;
- :mod:`.describer`: what convert needs of an attribute model (the descriptor channel);
- :mod:`.batches`: described in batches and handed to the MCAP writer.
"""
