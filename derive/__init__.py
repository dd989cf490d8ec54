"""vsgen.derive"""
