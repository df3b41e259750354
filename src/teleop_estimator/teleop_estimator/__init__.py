"""Online environment estimation (contact models x RLS variants, contact detection) at the slave
site.
"""
