"""placeholder"""
def library_fit(*a): raise NotImplementedError
