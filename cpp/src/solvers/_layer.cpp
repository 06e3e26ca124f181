// keeps the layer library non-empty
