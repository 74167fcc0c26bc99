"""pentabot.training"""
