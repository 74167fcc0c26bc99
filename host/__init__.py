"""pentabot.host"""
